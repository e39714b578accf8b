/* The mass-spring-damper of ../oscillator as an FMI 2.0 Co-Simulation FMU:
 *
 *     m x'' = F - k x - c x'       as   x' = v,  v' = (F - k x - c v) / m
 *     spring_force = k x + c v     (the force the part exerts on what holds it)
 *
 * fmi2DoStep integrates the states with RK4 in steps of at most 1e-3 s (communicationStepSize /
 * ceil(communicationStepSize / 1e-3)); F is held over the step, or ramped by its first derivative when one is
 * set with fmi2SetRealInputDerivatives (canInterpolateInputs). No output depends on the input at the same
 * instant (x, v and spring_force depend on the states only), so an order-0 coupling of the outputs works.
 * FMU states can be got, set and serialized (a copy of the variables and time).
 *
 * Value references (see modelDescription.xml): 0 x, 1 der(x), 2 v, 3 der(v), 4 F, 5 m, 6 k, 7 c,
 * 8 spring_force. The parameters and the start values of the states can be set only before initialization
 * ends.
 */

#define GUID "{7b0c51e2-3f64-4d0a-b6c1-0c05130a0a07}"
#define NVR 9
#define NX 2
#define NZ 0
#define CO_SIMULATION 1
#define FMU_STATE 1
#define SET_RULE 1
static const unsigned STATES[NX] = {0, 2};
static const unsigned DERIVS[NX] = {1, 3};
static const double START[NVR] = {1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 4.0, 0.4, 0.0};

#include "fmi2_model.h"

enum { X, DER_X, V, DER_V, F, M, K, C, SPRING_FORCE };

static void compute(Model *m) {
    double *v = m->v;
    v[DER_X] = v[V];
    v[DER_V] = (v[F] - v[K] * v[X] - v[C] * v[V]) / v[M];
    v[SPRING_FORCE] = v[K] * v[X] + v[C] * v[V];
}

static int settable(fmi2ValueReference vr) { return vr == X || vr == V || vr == F || vr == M || vr == K || vr == C; }

static const char *refuse_set(const Model *m, char type, fmi2ValueReference vr) {
    (void)type;
    if (vr == F || before_initialization_ends(m)) return NULL;
    return vr == X || vr == V ? "x, v: a state's start value can be set only before initialization ends"
                              : "m, k and c are parameters of variability fixed: set them before initialization "
                                "ends";
}

static void update_discrete(Model *m) { (void)m; }
static void indicators(const Model *m, double z[]) { (void)m; (void)z; }

static double partial(fmi2ValueReference unknown, fmi2ValueReference known, const Model *m) {
    (void)unknown; (void)known; (void)m;
    return 0.0; /* providesDirectionalDerivative is false */
}
