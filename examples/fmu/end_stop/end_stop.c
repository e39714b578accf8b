/* A position driven by a velocity input against an end stop, as an FMI 2.0 Model Exchange FMU with an event:
 *
 *     x' = u - contact * k * (x - 1)       contact = 1 while x > 1, switched at events only
 *     y  = x                                relative order 1: y' = x' depends on u
 *
 * The event indicator is x - 1; `contact` (the model's mode) changes only in the event iteration
 * (fmi2NewDiscreteStates), so the FMU needs `events = "at-steps"` in cosim_bus.fmi.
 * Value references: 0 x (= y), 1 der(x), 2 u, 3 k; Boolean 0 enabled (false: no stop, contact stays 0).
 */

#define GUID "{a3c9d2e4-51f7-4b1e-8e0d-0c05130a0a02}"
#define NVR 4
#define NX 1
#define NZ 1
static const unsigned STATES[NX] = {0};
static const unsigned DERIVS[NX] = {1};
static const double START[NVR] = {0.0, 0.0, 0.0, 10.0};
#define NB 1
static const int START_B[NB] = {1};

#include "fmi2_model.h"

static void compute(Model *m) { m->v[1] = m->v[2] - m->mode * m->v[3] * (m->v[0] - 1.0); }
static int settable(fmi2ValueReference vr) { return vr != 1; }
static void update_discrete(Model *m) { m->mode = m->b[0] && m->v[0] > 1.0; }
static void indicators(const Model *m, double z[]) { z[0] = m->v[0] - 1.0; }
static double partial(fmi2ValueReference unknown, fmi2ValueReference known, const Model *m) {
    if (unknown == known) return 1.0; /* y = x */
    if (unknown != 1) return 0.0;     /* der(x) = u - contact k (x - 1) */
    switch (known) {
    case 0: return -m->mode * m->v[3];
    case 2: return 1.0;
    case 3: return -m->mode * (m->v[0] - 1.0);
    default: return 0.0;
    }
}
