/* A source without inputs as an FMI 2.0 Model Exchange FMU: a harmonic oscillator in first-order form,
 *
 *     p' = w q,   q' = -w p,   y = A p        (p(0) = 0, q(0) = 1:  y = A sin(w t))
 *
 * The output y is a variable of its own that depends on the state p; the derivatives der(p) and der(q) are
 * variables of their own, as Modelica tools export them. No input: nothing steers y.
 *
 * Value references (see modelDescription.xml): 0 p, 1 der(p), 2 q, 3 der(q), 4 w, 5 A, 6 y.
 * The parameters and the start values of the states can be set only before initialization ends.
 */

#define GUID "{c2d8e0f5-9a1b-4e37-8f26-0c05130a0a04}"
#define NVR 7
#define NX 2
#define NZ 0
#define SET_RULE 1
static const unsigned STATES[NX] = {0, 2};
static const unsigned DERIVS[NX] = {1, 3};
static const double START[NVR] = {0.0, 0.0, 1.0, 0.0, 2.0, 1.5, 0.0};

#include "fmi2_model.h"

enum { P, DER_P, Q, DER_Q, W, A, Y };

static void compute(Model *m) {
    double *v = m->v;
    v[DER_P] = v[W] * v[Q];
    v[DER_Q] = -v[W] * v[P];
    v[Y] = v[A] * v[P];
}

static int settable(fmi2ValueReference vr) { return vr == P || vr == Q || vr == W || vr == A; }

static const char *refuse_set(const Model *m, char type, fmi2ValueReference vr) {
    (void)type; (void)vr;
    return before_initialization_ends(m) ? NULL
                                         : "the parameters w and A and the start values of the states p and q can "
                                           "be set only before initialization ends";
}

static void update_discrete(Model *m) { (void)m; }
static void indicators(const Model *m, double z[]) { (void)m; (void)z; }

static double partial(fmi2ValueReference unknown, fmi2ValueReference known, const Model *m) {
    const double *v = m->v;
    switch (unknown) {
    case DER_P: return known == Q ? v[W] : known == W ? v[Q] : 0.0;
    case DER_Q: return known == P ? -v[W] : known == W ? -v[P] : 0.0;
    case Y: return known == P ? v[A] : known == A ? v[P] : 0.0;
    default: return 0.0;
    }
}
