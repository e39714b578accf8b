/* Subsystem A of the paper's example (Gu & Asada 2004, Sec. 6.1) as an FMI 2.0 Model Exchange FMU.
 *
 *     x1' = x2
 *     x2' = -x1 - x2 - x3 + tan(u)
 *     x3' =  x1 + x2
 *     y   = x1
 *
 * Value references (see modelDescription.xml): 0 x1 (= y), 1 x2 (= der(x1)), 2 der(x2), 3 x3, 4 der(x3),
 * 5 u. The output y is an alias of the state x1, and der(x1) an alias of the state x2, as Modelica tools
 * generate them: that chain is how cosim_bus.fmi finds the relative order 2 of y.
 *
 * The FMI functions are in ../fmi2_model.h and ../fmi2_stubs.c. Build with: python examples/fmu/build.py
 */

#include <math.h>

#define GUID "{4f1e3b1c-8d2a-4c59-9a57-0c05130a0a01}"
#define NVR 6
#define NX 3
#define NZ 0
static const unsigned STATES[NX] = {0, 1, 3};
static const unsigned DERIVS[NX] = {1, 2, 4};
static const double START[NVR] = {1.0, 1.0, 0.0, 1.0, 0.0, 0.0};

#include "fmi2_model.h"

static void compute(Model *m) {
    double x1 = m->v[0], x2 = m->v[1], x3 = m->v[3], u = m->v[5];
    m->v[2] = -x1 - x2 - x3 + tan(u);
    m->v[4] = x1 + x2;
}

static int settable(fmi2ValueReference vr) { return vr != 2 && vr != 4; } /* not the derivatives */
static void update_discrete(Model *m) { (void)m; }
static void indicators(const Model *m, double z[]) { (void)m; (void)z; }

/* partial derivatives of the computed variables and the output (value references: 0 x1 = y, 1 x2 = der(x1),
 * 2 der(x2), 3 x3, 4 der(x3), 5 u) */
static double partial(fmi2ValueReference unknown, fmi2ValueReference known, const Model *m) {
    if (unknown == known) return 1.0; /* y = x1, der(x1) = x2 */
    if (unknown == 2) {
        if (known == 5) {
            double t = tan(m->v[5]);
            return 1.0 + t * t;
        }
        return known == 0 || known == 1 || known == 3 ? -1.0 : 0.0;
    }
    if (unknown == 4) return known == 0 || known == 1 ? 1.0 : 0.0;
    return 0.0;
}
