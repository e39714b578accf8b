/* Subsystem A of the paper's example (Gu & Asada 2004, Sec. 6.1) as an FMI 3.0 Model Exchange FMU: the
 * equations of ../paper_a/paper_a.c,
 *
 *     x1' = x2
 *     x2' = -x1 - x2 - x3 + tan(u)
 *     x3' =  x1 + x2
 *     y   = x1
 *
 * declared as FMI 3.0 wants it: every variable has a value reference of its own (FMI 3.0 has no aliases by a
 * shared value reference), so y and the derivatives are variables of their own.
 *
 * Value references (see modelDescription.xml): 0 time, 1 x1, 2 der(x1), 3 x2, 4 der(x2), 5 x3, 6 der(x3),
 * 7 u, 8 y. The start values of the states can be set only before initialization ends.
 *
 * The FMI functions are in ../fmi3_model.h and ../fmi3_stubs.c. Build with: python examples/fmu/build.py
 */

#include <math.h>

#define INSTANTIATION_TOKEN "{4f1e3b1c-8d2a-4c59-9a57-0c05130a0a06}"
#define NVR 9
#define NX 3
#define SET_RULE 1
static const unsigned STATES[NX] = {1, 3, 5};
static const unsigned DERIVS[NX] = {2, 4, 6};
static const double START[NVR] = {0.0, 1.0, 0.0, 1.0, 0.0, 1.0, 0.0, 0.0, 0.0};

#include "fmi3_model.h"

enum { TIME, X1, DER_X1, X2, DER_X2, X3, DER_X3, U, Y };

static void compute(Model *m) {
    double *v = m->v;
    v[DER_X1] = v[X2];
    v[DER_X2] = -v[X1] - v[X2] - v[X3] + tan(v[U]);
    v[DER_X3] = v[X1] + v[X2];
    v[Y] = v[X1];
}

static int settable(fmi3ValueReference vr) { return vr == X1 || vr == X2 || vr == X3 || vr == U; }

static const char *refuse_set(const Model *m, fmi3ValueReference vr) {
    if (vr == U || before_initialization_ends(m)) return NULL;
    return "x1, x2, x3: a state's start value can be set only before initialization ends (set the states with "
           "fmi3SetContinuousStates)";
}

static double partial(fmi3ValueReference unknown, fmi3ValueReference known, const Model *m) {
    switch (unknown) {
    case Y: return known == X1 ? 1.0 : 0.0;
    case DER_X1: return known == X2 ? 1.0 : 0.0;
    case DER_X2:
        if (known == U) {
            double t = tan(m->v[U]);
            return 1.0 + t * t;
        }
        return known == X1 || known == X2 || known == X3 ? -1.0 : 0.0;
    case DER_X3: return known == X1 || known == X2 ? 1.0 : 0.0;
    default: return 0.0;
    }
}
