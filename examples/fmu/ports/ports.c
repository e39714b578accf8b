/* An FMI 2.0 Model Exchange FMU with inputs and outputs of every kind a tool export has:
 *
 *     x' = enable ? gain * gear * u - x : -x
 *     y = x (an alias of the state: the same value reference)
 *     count = the number of event iterations so far (fmi2NewDiscreteStates calls), positive = x > 0
 *
 * Inputs: u (Real, continuous), gain (Real, discrete), gear (Integer), enable (Boolean). The discrete ones
 * can be set only in instantiated, initialization or event mode: fmi2SetReal of gain, fmi2SetInteger of gear
 * or fmi2SetBoolean of enable in continuous-time mode returns fmi2Error and logs why, as the Reference FMU
 * Feedthrough does. count and positive are discrete outputs: they change only in the event iteration, and
 * positive follows x through the event indicator x. fmi2NewDiscreteStates leaves eventInfo->nextEventTime
 * untouched (no time event is ever defined): a caller that reuses the structure must not read it.
 *
 * Value references (see modelDescription.xml): Real 0 x (= y), 1 der(x), 2 u, 3 gain; Integer 0 gear,
 * 1 count; Boolean 0 enable, 1 positive.
 */

#define GUID "{e5f1a7b3-2c48-4d9e-a0b5-0c05130a0a05}"
#define NVR 4
#define NX 1
#define NZ 1
#define NI 2
#define NB 2
#define SET_RULE 1
#define KEEP_NEXT_EVENT_TIME 1
static const unsigned STATES[NX] = {0};
static const unsigned DERIVS[NX] = {1};
static const double START[NVR] = {-1.0, 0.0, 0.0, 1.0};
static const int START_I[NI] = {1, 0};
static const int START_B[NB] = {1, 0};

#include "fmi2_model.h"

enum { X, DER_X, U, GAIN };      /* Real */
enum { GEAR, COUNT };            /* Integer */
enum { ENABLE, POSITIVE };       /* Boolean */

static void compute(Model *m) {
    double x = m->v[X];
    m->v[DER_X] = m->b[ENABLE] ? m->v[GAIN] * m->i[GEAR] * m->v[U] - x : -x;
}

static int settable(fmi2ValueReference vr) { return vr != DER_X; }

static const char *refuse_set(const Model *m, char type, fmi2ValueReference vr) {
    if (type == 'R' && vr == U) return NULL; /* a continuous input: in any mode */
    if (type == 'R' && vr == X)
        return before_initialization_ends(m) ? NULL : "x: a state's start value can be set only before "
                                                      "initialization ends";
    if (type == 'I' && vr == COUNT) return "count: an output cannot be set";
    if (type == 'B' && vr == POSITIVE) return "positive: an output cannot be set";
    if (discrete_inputs_settable(m)) return NULL;
    return type == 'R' ? "gain: a discrete input can be set only in instantiated, initialization or event mode"
         : type == 'I' ? "gear: a discrete input can be set only in instantiated, initialization or event mode"
                       : "enable: a discrete input can be set only in instantiated, initialization or event mode";
}

static void update_discrete(Model *m) {
    m->i[COUNT] += 1;
    m->b[POSITIVE] = m->v[X] > 0.0;
}

static void indicators(const Model *m, double z[]) { z[0] = m->v[X]; }

static double partial(fmi2ValueReference unknown, fmi2ValueReference known, const Model *m) {
    if (unknown == X) return known == X ? 1.0 : 0.0; /* y = x */
    if (unknown != DER_X) return 0.0;
    double on = m->b[ENABLE] ? 1.0 : 0.0;
    switch (known) {
    case X: return -1.0;
    case U: return on * m->v[GAIN] * m->i[GEAR];
    case GAIN: return on * m->i[GEAR] * m->v[U];
    default: return 0.0;
    }
}
