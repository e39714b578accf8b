/* The model-specific FMI 2.0 functions, written once for the example FMUs of this folder.
 *
 * A model defines, before including this file:
 *   GUID            its guid (as in modelDescription.xml)
 *   NVR             number of value references: every Real variable is m->v[vr]
 *   NX              number of continuous states, NZ number of event indicators (0: none)
 *   STATES, DERIVS  static const unsigned arrays of NX value references: the states and their derivatives
 *   START           static const double array of NVR start values
 *   NI, START_I     optionally: Integer variables (m->i[vr]) and their start values; NB, START_B Booleans
 * and, optionally:
 *   CO_SIMULATION   the FMU is a Co-Simulation FMU (and not a Model Exchange one): fmi2DoStep integrates the
 *                   states with RK4 in steps of at most RK4_STEP (default 1e-3 s); a Real input is held over
 *                   the step, or ramped by the first derivative given with fmi2SetRealInputDerivatives
 *   OUTPUT_DERIVATIVES  (with CO_SIMULATION) fmi2GetRealOutputDerivatives asks the model's output_derivative
 *   FMU_STATE       fmi2GetFMUstate, fmi2SetFMUstate, fmi2FreeFMUstate and their serialization work (otherwise
 *                   they return fmi2Error): an FMU state is a copy of the variables, time and mode
 *   SET_RULE        the model defines refuse_set (below): which variables may be set in which mode
 *   WRITE_NO_EVENT_INFO  fmi2NewDiscreteStates writes no field of eventInfo (an FMU that leaves them as they
 *                   are; the standard's callers hand in a zeroed structure)
 *   KEEP_NEXT_EVENT_TIME  fmi2NewDiscreteStates leaves eventInfo->nextEventTime as the caller left it when
 *                   it defines no next event time (the standard allows it: the value is then not to be read)
 * and, after it, the functions declared below: the equations (derivatives and other computed variables
 * from the states and inputs), their partial derivatives (for fmi2GetDirectionalDerivative), which value
 * references may be set, the discrete-state update of the event iteration, and the event indicators.
 * `mode` is the model's one discrete state, changed only by update_discrete.
 *
 * The instance follows the FMI mode it is in (m->phase) and logs its errors through the logger callback it
 * got in fmi2Instantiate.
 */

#ifndef COSIM_EXAMPLE_FMI2_MODEL_H
#define COSIM_EXAMPLE_FMI2_MODEL_H

#include <math.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2.h"

#ifndef NI
#define NI 0
#endif
#ifndef NB
#define NB 0
#endif
#ifndef RK4_STEP
#define RK4_STEP 1e-3
#endif
#if defined(CO_SIMULATION) && NZ > 0
#error "the Co-Simulation part of fmi2_model.h handles no event indicators"
#endif

/* the FMI 2.0 modes an instance goes through */
typedef enum { PHASE_INSTANTIATED, PHASE_INITIALIZATION, PHASE_EVENT, PHASE_CONTINUOUS, PHASE_STEP,
               PHASE_TERMINATED } Phase;

static const char *const PHASE_NAMES[] = {"instantiated", "initialization", "event", "continuous-time",
                                          "step", "terminated"};

typedef struct {
    /* what an FMU state holds: everything up to `dv` */
    double v[NVR];
    int i[NI > 0 ? NI : 1]; /* Integer variables, by value reference */
    int b[NB > 0 ? NB : 1]; /* Boolean variables, by value reference */
    double time;
    int mode;
    /* the instance */
    double dv[NVR];         /* Co-Simulation: the first derivatives of Real inputs for the next step, or 0 */
    Phase phase;
    fmi2Type type;
    fmi2CallbackFunctions cb;
    char *name;
} Model;

#define MODEL_STATE_BYTES offsetof(Model, dv)

static void compute(Model *m);                /* the computed variables, from states, inputs and mode */
static int settable(fmi2ValueReference vr);   /* whether fmi2SetReal may set vr */
static void update_discrete(Model *m);        /* the event iteration's update of mode */
static void indicators(const Model *m, double z[]);
static double partial(fmi2ValueReference unknown, fmi2ValueReference known, const Model *m); /* d unknown/d known */
#ifdef SET_RULE
/* NULL when variable vr of type 'R' (Real), 'I' (Integer) or 'B' (Boolean) may be set in the instance's
 * current mode (m->phase), else why not (a message naming the variable) */
static const char *refuse_set(const Model *m, char type, fmi2ValueReference vr);
#endif

#ifdef SET_RULE
/* the modes in which variables of each kind may be set (for refuse_set): parameters of variability fixed and
 * start values of states before initialization ends, discrete inputs also in event mode */
static inline int before_initialization_ends(const Model *m) {
    return m->phase == PHASE_INSTANTIATED || m->phase == PHASE_INITIALIZATION;
}
static inline int discrete_inputs_settable(const Model *m) {
    return before_initialization_ends(m) || m->phase == PHASE_EVENT;
}
#endif

/* -- logging ------------------------------------------------------------------------------------------ */

/* The logger takes a format string: the message is passed as one, each '%' written "%%". */
static void log_through(const fmi2CallbackFunctions *cb, const char *name, fmi2Status status, const char *fmt,
                        va_list args) {
    if (cb == NULL || cb->logger == NULL) return;
    char text[512], escaped[1024];
    vsnprintf(text, sizeof text, fmt, args);
    size_t k = 0;
    for (const char *p = text; *p != '\0' && k + 2 < sizeof escaped; p++) {
        if (*p == '%') escaped[k++] = '%';
        escaped[k++] = *p;
    }
    escaped[k] = '\0';
    const char *category = status == fmi2OK ? "logAll" : status == fmi2Warning ? "logStatusWarning"
                                                                                : "logStatusError";
    cb->logger(cb->componentEnvironment, name != NULL ? name : "", status, category, escaped);
}

static void log_cb(const fmi2CallbackFunctions *cb, const char *name, fmi2Status status, const char *fmt, ...) {
    va_list args;
    va_start(args, fmt);
    log_through(cb, name, status, fmt, args);
    va_end(args);
}

/* logs the message as an error of instance m and returns fmi2Error */
static fmi2Status fail(const Model *m, const char *fmt, ...) {
    va_list args;
    va_start(args, fmt);
    log_through(&m->cb, m->name, fmi2Error, fmt, args);
    va_end(args);
    return fmi2Error;
}

/* -- creation, modes ---------------------------------------------------------------------------------- */

#ifdef CO_SIMULATION
#define OFFERED_TYPE fmi2CoSimulation
#define OFFERED_NAME "Co-Simulation"
#else
#define OFFERED_TYPE fmi2ModelExchange
#define OFFERED_NAME "Model Exchange"
#endif

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String resources,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible, fmi2Boolean logging) {
    (void)resources; (void)visible; (void)logging;
    if (functions == NULL) return NULL;
    if (type != OFFERED_TYPE) {
        log_cb(functions, name, fmi2Error, "fmi2Instantiate: this FMU is for " OFFERED_NAME " only");
        return NULL;
    }
    if (guid == NULL || strcmp(guid, GUID) != 0) {
        log_cb(functions, name, fmi2Error, "fmi2Instantiate: guid %s is not this FMU's %s", guid ? guid : "NULL",
               GUID);
        return NULL;
    }
    Model *m = (Model *)calloc(1, sizeof(Model));
    if (m == NULL) return NULL;
    size_t len = name != NULL ? strlen(name) : 0;
    m->name = (char *)malloc(len + 1);
    if (m->name == NULL) {
        free(m);
        return NULL;
    }
    memcpy(m->name, name != NULL ? name : "", len + 1);
    m->cb = *functions;
    m->type = type;
    m->phase = PHASE_INSTANTIATED;
    memcpy(m->v, START, sizeof(m->v));
#if NI > 0
    memcpy(m->i, START_I, sizeof(m->i));
#endif
#if NB > 0
    memcpy(m->b, START_B, sizeof(m->b));
#endif
    return m;
}

void fmi2FreeInstance(fmi2Component c) {
    Model *m = (Model *)c;
    if (m == NULL) return;
    free(m->name);
    free(m);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tolDefined, fmi2Real tol, fmi2Real start,
                               fmi2Boolean stopDefined, fmi2Real stop) {
    (void)tolDefined; (void)tol; (void)stopDefined; (void)stop;
    ((Model *)c)->time = start;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    ((Model *)c)->phase = PHASE_INITIALIZATION;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    Model *m = (Model *)c;
    m->phase = m->type == fmi2CoSimulation ? PHASE_STEP : PHASE_EVENT;
    return fmi2OK;
}

fmi2Status fmi2EnterEventMode(fmi2Component c) {
    ((Model *)c)->phase = PHASE_EVENT;
    return fmi2OK;
}

fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c) {
    ((Model *)c)->phase = PHASE_CONTINUOUS;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c) {
    ((Model *)c)->phase = PHASE_TERMINATED;
    return fmi2OK;
}

/* -- getting and setting variables -------------------------------------------------------------------- */

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real value[]) {
    Model *m = (Model *)c;
    compute(m);
    for (size_t i = 0; i < n; i++) {
        if (vr[i] >= NVR) return fail(m, "fmi2GetReal: no Real variable has value reference %u", vr[i]);
        value[i] = m->v[vr[i]];
    }
    return fmi2OK;
}

/* whether variable vr of the type may be set now: fmi2OK, or the error, logged */
static fmi2Status check_set(const Model *m, const char *function, char type, fmi2ValueReference vr) {
#ifdef SET_RULE
    const char *why = refuse_set(m, type, vr);
    if (why != NULL) return fail(m, "%s: %s (the FMU is in %s mode)", function, why, PHASE_NAMES[m->phase]);
#else
    (void)m; (void)function; (void)type; (void)vr;
#endif
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real value[]) {
    Model *m = (Model *)c;
    for (size_t i = 0; i < n; i++) { /* all or none */
        if (vr[i] >= NVR || !settable(vr[i]))
            return fail(m, "fmi2SetReal: value reference %u is no Real variable that can be set", vr[i]);
        if (check_set(m, "fmi2SetReal", 'R', vr[i]) != fmi2OK) return fmi2Error;
    }
    for (size_t i = 0; i < n; i++) m->v[vr[i]] = value[i];
    return fmi2OK;
}

static fmi2Status get_ints(const Model *m, const char *function, const int *from, size_t size,
                           const fmi2ValueReference vr[], size_t n, int out[]) {
    for (size_t k = 0; k < n; k++) {
        if (vr[k] >= size) return fail(m, "%s: no variable has value reference %u", function, vr[k]);
        out[k] = from[vr[k]];
    }
    return fmi2OK;
}

static fmi2Status set_ints(Model *m, const char *function, char type, int *to, size_t size,
                           const fmi2ValueReference vr[], size_t n, const int in[]) {
    for (size_t k = 0; k < n; k++) {
        if (vr[k] >= size) return fail(m, "%s: no variable has value reference %u", function, vr[k]);
        if (check_set(m, function, type, vr[k]) != fmi2OK) return fmi2Error;
    }
    for (size_t k = 0; k < n; k++) to[vr[k]] = type == 'B' ? in[k] != 0 : in[k];
    return fmi2OK;
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer v[]) {
    Model *m = (Model *)c;
    return get_ints(m, "fmi2GetInteger", m->i, NI, vr, n, v);
}
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer v[]) {
    Model *m = (Model *)c;
    return set_ints(m, "fmi2SetInteger", 'I', m->i, NI, vr, n, v);
}
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean v[]) {
    Model *m = (Model *)c;
    return get_ints(m, "fmi2GetBoolean", m->b, NB, vr, n, v);
}
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean v[]) {
    Model *m = (Model *)c;
    return set_ints(m, "fmi2SetBoolean", 'B', m->b, NB, vr, n, v);
}

/* -- Model Exchange ----------------------------------------------------------------------------------- */

fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *info) {
#if defined(WRITE_NO_EVENT_INFO)
    (void)info; /* every field as the caller left it: a caller must hand in a zeroed structure each time */
#elif defined(KEEP_NEXT_EVENT_TIME)
    info->newDiscreteStatesNeeded = fmi2False;
    info->terminateSimulation = fmi2False;
    info->nominalsOfContinuousStatesChanged = fmi2False;
    info->valuesOfContinuousStatesChanged = fmi2False;
    info->nextEventTimeDefined = fmi2False; /* info->nextEventTime: untouched */
#else
    memset(info, 0, sizeof(*info));
#endif
    update_discrete((Model *)c);
    return fmi2OK;
}

fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean noPrior, fmi2Boolean *event,
                                       fmi2Boolean *terminate) {
    (void)c; (void)noPrior;
    *event = 0;
    *terminate = 0;
    return fmi2OK;
}

fmi2Status fmi2SetTime(fmi2Component c, fmi2Real t) { ((Model *)c)->time = t; return fmi2OK; }

fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t n) {
    Model *m = (Model *)c;
    if (n != NX) return fail(m, "fmi2SetContinuousStates: %zu states given, the FMU has %d", n, NX);
    for (size_t i = 0; i < n; i++) m->v[STATES[i]] = x[i];
    return fmi2OK;
}

fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t n) {
    Model *m = (Model *)c;
    if (n != NX) return fail(m, "fmi2GetContinuousStates: %zu states asked for, the FMU has %d", n, NX);
    for (size_t i = 0; i < n; i++) x[i] = m->v[STATES[i]];
    return fmi2OK;
}

fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real dx[], size_t n) {
    Model *m = (Model *)c;
    if (n != NX) return fail(m, "fmi2GetDerivatives: %zu derivatives asked for, the FMU has %d states", n, NX);
    compute(m);
    for (size_t i = 0; i < n; i++) dx[i] = m->v[DERIVS[i]];
    return fmi2OK;
}

fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real z[], size_t n) {
    if (n != NZ) return fail((const Model *)c, "fmi2GetEventIndicators: %zu asked for, the FMU has %d", n, NZ);
    if (n) indicators((const Model *)c, z);
    return fmi2OK;
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference unknown[], size_t n_unknown,
                                        const fmi2ValueReference known[], size_t n_known, const fmi2Real seed[],
                                        fmi2Real out[]) {
    const Model *m = (const Model *)c;
    for (size_t i = 0; i < n_unknown; i++) {
        out[i] = 0.0;
        for (size_t j = 0; j < n_known; j++) out[i] += partial(unknown[i], known[j], m) * seed[j];
    }
    return fmi2OK;
}

/* -- FMU states --------------------------------------------------------------------------------------- */

#ifdef FMU_STATE
/* a serialized FMU state: this tag and the state's size, then the state's bytes */
#define STATE_TAG 0x32534d46u /* "FMS2" */

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s) {
    Model *m = (Model *)c;
    if (*s == NULL) *s = malloc(MODEL_STATE_BYTES); /* else: a state this FMU gave before, to overwrite */
    if (*s == NULL) return fail(m, "fmi2GetFMUstate: out of memory");
    memcpy(*s, m, MODEL_STATE_BYTES);
    return fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) {
    Model *m = (Model *)c;
    if (s == NULL) return fail(m, "fmi2SetFMUstate: no state given");
    memcpy(m, s, MODEL_STATE_BYTES);
    return fmi2OK;
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s) {
    (void)c;
    if (s != NULL) {
        free(*s);
        *s = NULL;
    }
    return fmi2OK;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *n) {
    (void)c; (void)s;
    *n = 2 * sizeof(unsigned) + MODEL_STATE_BYTES;
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n) {
    Model *m = (Model *)c;
    unsigned head[2] = {STATE_TAG, (unsigned)MODEL_STATE_BYTES};
    if (s == NULL || n < sizeof head + MODEL_STATE_BYTES)
        return fail(m, "fmi2SerializeFMUstate: no state, or a buffer of %zu bytes is too small", n);
    memcpy(b, head, sizeof head);
    memcpy(b + sizeof head, s, MODEL_STATE_BYTES);
    return fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t n, fmi2FMUstate *s) {
    Model *m = (Model *)c;
    unsigned head[2];
    if (n != sizeof head + MODEL_STATE_BYTES)
        return fail(m, "fmi2DeSerializeFMUstate: %zu bytes are no state of this FMU", n);
    memcpy(head, b, sizeof head);
    if (head[0] != STATE_TAG || head[1] != MODEL_STATE_BYTES)
        return fail(m, "fmi2DeSerializeFMUstate: the bytes are no state of this FMU");
    if (*s == NULL) *s = malloc(MODEL_STATE_BYTES);
    if (*s == NULL) return fail(m, "fmi2DeSerializeFMUstate: out of memory");
    memcpy(*s, b + sizeof head, MODEL_STATE_BYTES);
    return fmi2OK;
}
#else
fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s) {
    (void)s; return fail((Model *)c, "fmi2GetFMUstate: not offered by this FMU");
}
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) {
    (void)s; return fail((Model *)c, "fmi2SetFMUstate: not offered by this FMU");
}
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s) {
    (void)s; return fail((Model *)c, "fmi2FreeFMUstate: not offered by this FMU");
}
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *n) {
    (void)s; (void)n; return fail((Model *)c, "fmi2SerializedFMUstateSize: not offered by this FMU");
}
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n) {
    (void)s; (void)b; (void)n; return fail((Model *)c, "fmi2SerializeFMUstate: not offered by this FMU");
}
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t n, fmi2FMUstate *s) {
    (void)b; (void)n; (void)s; return fail((Model *)c, "fmi2DeSerializeFMUstate: not offered by this FMU");
}
#endif

/* -- Co-Simulation ------------------------------------------------------------------------------------ */

#ifdef CO_SIMULATION
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    Model *m = (Model *)c;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] >= NVR || !settable(vr[i]))
            return fail(m, "fmi2SetRealInputDerivatives: value reference %u is no Real input", vr[i]);
        if (order[i] != 1)
            return fail(m, "fmi2SetRealInputDerivatives: derivatives of order %d are not taken (only 1)", order[i]);
        if (check_set(m, "fmi2SetRealInputDerivatives", 'R', vr[i]) != fmi2OK) return fmi2Error;
    }
    for (size_t i = 0; i < n; i++) m->dv[vr[i]] = value[i];
    return fmi2OK;
}

#ifdef OUTPUT_DERIVATIVES
/* the model's d^order vr / dt^order at the communication point, with the inputs as set; 0 if it has none */
static int output_derivative(Model *m, fmi2ValueReference vr, int order, double *value);

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                        const fmi2Integer order[], fmi2Real value[]) {
    Model *m = (Model *)c;
    compute(m);  /* with the inputs set since the last step */
    for (size_t i = 0; i < n; i++) {
        if (vr[i] >= NVR || !output_derivative(m, vr[i], order[i], &value[i]))
            return fail(m, "fmi2GetRealOutputDerivatives: no derivative of order %d of value reference %u",
                        order[i], vr[i]);
    }
    return fmi2OK;
}
#else
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                        const fmi2Integer order[], fmi2Real value[]) {
    (void)vr; (void)order; (void)value;
    if (n == 0) return fmi2OK;
    return fail((Model *)c, "fmi2GetRealOutputDerivatives: not offered (maxOutputDerivativeOrder is 0)");
}
#endif

/* the state derivatives at time t0 + s of the step from t0, the ramped inputs at their values there */
static void derivatives_at(Model *m, double t0, double s, const double u0[], const double x[], double dx[]) {
    m->time = t0 + s;
    for (int vr = 0; vr < NVR; vr++)
        if (m->dv[vr] != 0.0) m->v[vr] = u0[vr] + m->dv[vr] * s;
    for (int i = 0; i < NX; i++) m->v[STATES[i]] = x[i];
    compute(m);
    for (int i = 0; i < NX; i++) dx[i] = m->v[DERIVS[i]];
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    Model *m = (Model *)c;
    (void)noSetFMUStatePriorToCurrentPoint;
    if (m->phase != PHASE_STEP) return fail(m, "fmi2DoStep: called in %s mode", PHASE_NAMES[m->phase]);
    if (!(h >= 0.0)) return fail(m, "fmi2DoStep: step size %g", h);
    if (fabs(t - m->time) > 1e-9 * (1.0 + fabs(t)))
        return fail(m, "fmi2DoStep: the communication point %.17g is not the FMU's time %.17g", t, m->time);
    double u0[NVR], x[NX > 0 ? NX : 1], k1[NX > 0 ? NX : 1], k2[NX > 0 ? NX : 1], k3[NX > 0 ? NX : 1],
        k4[NX > 0 ? NX : 1], y[NX > 0 ? NX : 1];
    memcpy(u0, m->v, sizeof u0);
    long steps = (long)ceil(h / RK4_STEP - 1e-9);
    if (steps < 1) steps = 1;
    double dt = h / (double)steps;
    for (int i = 0; i < NX; i++) x[i] = m->v[STATES[i]];
    for (long k = 0; k < steps; k++) {
        double s = (double)k * dt;
        derivatives_at(m, t, s, u0, x, k1);
        for (int i = 0; i < NX; i++) y[i] = x[i] + 0.5 * dt * k1[i];
        derivatives_at(m, t, s + 0.5 * dt, u0, y, k2);
        for (int i = 0; i < NX; i++) y[i] = x[i] + 0.5 * dt * k2[i];
        derivatives_at(m, t, s + 0.5 * dt, u0, y, k3);
        for (int i = 0; i < NX; i++) y[i] = x[i] + dt * k3[i];
        derivatives_at(m, t, s + dt, u0, y, k4);
        for (int i = 0; i < NX; i++) x[i] += dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
    }
    /* the end of the step: the states reached, a ramped input at its value there (its derivative used up) */
    for (int vr = 0; vr < NVR; vr++) {
        if (m->dv[vr] != 0.0) m->v[vr] = u0[vr] + m->dv[vr] * h;
        m->dv[vr] = 0.0;
    }
    for (int i = 0; i < NX; i++) m->v[STATES[i]] = x[i];
    m->time = t + h;
    compute(m);
    return fmi2OK;
}

fmi2Status fmi2CancelStep(fmi2Component c) {
    return fail((Model *)c, "fmi2CancelStep: fmi2DoStep never returns fmi2Pending here");
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind kind, fmi2Status *value) {
    (void)value;
    return fail((Model *)c, "fmi2GetStatus: no status of kind %d (fmi2DoStep is never asynchronous)", (int)kind);
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind kind, fmi2Real *value) {
    Model *m = (Model *)c;
    if (kind != fmi2LastSuccessfulTime) return fail(m, "fmi2GetRealStatus: no Real status of kind %d", (int)kind);
    *value = m->time;
    return fmi2OK;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind kind, fmi2Integer *value) {
    (void)value;
    return fail((Model *)c, "fmi2GetIntegerStatus: no Integer status of kind %d", (int)kind);
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind kind, fmi2Boolean *value) {
    if (kind != fmi2Terminated)
        return fail((Model *)c, "fmi2GetBooleanStatus: no Boolean status of kind %d", (int)kind);
    *value = fmi2False;
    return fmi2OK;
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind kind, fmi2String *value) {
    (void)value;
    return fail((Model *)c, "fmi2GetStringStatus: no String status of kind %d", (int)kind);
}
#endif

#endif
