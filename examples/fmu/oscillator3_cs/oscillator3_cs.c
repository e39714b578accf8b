/* The mass-spring-damper of ../oscillator as an FMI 3.0 Co-Simulation FMU:
 *
 *     m x'' = F - k x - c x'       as   x' = v,  v' = (F - k x - c v) / m
 *     spring_force = k x + c v
 *
 * fmi3DoStep integrates the states with RK4 in steps of at most 1e-3 s (communicationStepSize /
 * ceil(communicationStepSize / 1e-3)), F held over the step. No output depends on the input at the same
 * instant. FMU states can be got, set and serialized (a copy of the variables and time). No event mode.
 *
 * Value references (see modelDescription.xml): 0 time, 1 x, 2 der(x), 3 v, 4 der(v), 5 F, 6 m, 7 k, 8 c,
 * 9 spring_force. The parameters and the start values of the states can be set only before initialization
 * ends.
 */

#define INSTANTIATION_TOKEN "{7b0c51e2-3f64-4d0a-b6c1-0c05130a0a08}"
#define NVR 10
#define NX 2
#define CO_SIMULATION 1
#define SET_RULE 1
static const unsigned STATES[NX] = {1, 3};
static const unsigned DERIVS[NX] = {2, 4};
static const double START[NVR] = {0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 4.0, 0.4, 0.0};

#include "fmi3_model.h"

enum { TIME, X, DER_X, V, DER_V, F, M, K, C, SPRING_FORCE };

static void compute(Model *m) {
    double *v = m->v;
    v[DER_X] = v[V];
    v[DER_V] = (v[F] - v[K] * v[X] - v[C] * v[V]) / v[M];
    v[SPRING_FORCE] = v[K] * v[X] + v[C] * v[V];
}

static int settable(fmi3ValueReference vr) { return vr == X || vr == V || vr == F || vr == M || vr == K || vr == C; }

static const char *refuse_set(const Model *m, fmi3ValueReference vr) {
    if (vr == F || before_initialization_ends(m)) return NULL;
    return vr == X || vr == V ? "x, v: a state's start value can be set only before initialization ends"
                              : "m, k and c are parameters of variability fixed: set them before initialization "
                                "ends";
}

static double partial(fmi3ValueReference unknown, fmi3ValueReference known, const Model *m) {
    (void)unknown; (void)known; (void)m;
    return 0.0; /* providesDirectionalDerivatives is false */
}
