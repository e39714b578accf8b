/* A mass-spring-damper as an FMI 2.0 Model Exchange FMU, declared as Modelica tools export one:
 *
 *     m x'' = F - k x - c x'       as   x' = v,  v' = (F - k x - c v) / m
 *
 * The output x is the state x itself (causality output); the derivatives der(x) and der(v) are variables of
 * their own, with value references of their own: der(x) equals v but is no alias of it. The relative order 2
 * of x with respect to F shows only through the model structure's dependencies (der(x) depends on v, der(v)
 * on F), not through a chain of aliases.
 *
 * Value references (see modelDescription.xml): 0 x, 1 der(x), 2 v, 3 der(v), 4 F, 5 m, 6 k, 7 c.
 * The parameters and the start values of the states can be set only before initialization ends.
 */

#define GUID "{7b0c51e2-3f64-4d0a-b6c1-0c05130a0a03}"
#define NVR 8
#define NX 2
#define NZ 0
#define SET_RULE 1
static const unsigned STATES[NX] = {0, 2};
static const unsigned DERIVS[NX] = {1, 3};
static const double START[NVR] = {1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 4.0, 0.4};

#include "fmi2_model.h"

enum { X, DER_X, V, DER_V, F, M, K, C };

static void compute(Model *m) {
    double *v = m->v;
    v[DER_X] = v[V];
    v[DER_V] = (v[F] - v[K] * v[X] - v[C] * v[V]) / v[M];
}

static int settable(fmi2ValueReference vr) { return vr != DER_X && vr != DER_V; }

static const char *refuse_set(const Model *m, char type, fmi2ValueReference vr) {
    (void)type;
    if (vr == F || before_initialization_ends(m)) return NULL;
    return vr == X || vr == V ? "a state's start value can be set only before initialization ends (set the "
                                "states with fmi2SetContinuousStates)"
                              : "m, k and c are parameters of variability fixed: set them before initialization "
                                "ends";
}

static void update_discrete(Model *m) { (void)m; }
static void indicators(const Model *m, double z[]) { (void)m; (void)z; }

static double partial(fmi2ValueReference unknown, fmi2ValueReference known, const Model *m) {
    const double *v = m->v;
    if (unknown == X) return known == X ? 1.0 : 0.0;  /* the output x */
    if (unknown == DER_X) return known == V ? 1.0 : 0.0;
    if (unknown != DER_V) return 0.0;
    switch (known) {
    case X: return -v[K] / v[M];
    case V: return -v[C] / v[M];
    case F: return 1.0 / v[M];
    case M: return -(v[F] - v[K] * v[X] - v[C] * v[V]) / (v[M] * v[M]);
    case K: return -v[X] / v[M];
    case C: return -v[V] / v[M];
    default: return 0.0;
    }
}
