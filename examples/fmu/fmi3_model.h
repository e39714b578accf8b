/* The model-specific FMI 3.0 functions, written once for the example FMUs of this folder, in the spirit of
 * fmi2_model.h: a model defines its variables, start values and equations, and includes this file.
 *
 * A model defines, before including this file:
 *   INSTANTIATION_TOKEN  its instantiationToken (as in modelDescription.xml)
 *   NVR             number of value references: every Float64 variable is m->v[vr]; value reference 0 is the
 *                   independent variable `time` (kept equal to m->time)
 *   NX              number of continuous states
 *   STATES, DERIVS  static const unsigned arrays of NX value references: the states and their derivatives
 *   START           static const double array of NVR start values
 * and, optionally:
 *   CO_SIMULATION   the FMU is a Co-Simulation FMU (and not a Model Exchange one): fmi3DoStep integrates the
 *                   states with RK4 in steps of at most RK4_STEP (default 1e-3 s), the inputs held
 *   SET_RULE        the model defines refuse_set (below): which variables may be set in which mode
 * and, after it, the functions declared below. There are no event indicators, no discrete states and no
 * variables of other types than Float64 (their getters and setters, in fmi3_stubs.c, refuse). FMU states
 * (get, set, serialize) are a copy of the variables and time.
 *
 * The instance follows the FMI mode it is in (m->phase), refuses a call not allowed in it, and logs its
 * errors through the logMessage callback it got when instantiated.
 */

#ifndef COSIM_EXAMPLE_FMI3_MODEL_H
#define COSIM_EXAMPLE_FMI3_MODEL_H

#include <math.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3.h"

#ifndef RK4_STEP
#define RK4_STEP 1e-3
#endif
#define TIME_VR 0

/* the FMI 3.0 modes an instance goes through (configuration modes are not offered) */
typedef enum { PHASE_INSTANTIATED, PHASE_INITIALIZATION, PHASE_EVENT, PHASE_CONTINUOUS, PHASE_STEP,
               PHASE_TERMINATED } Phase;

static const char *const PHASE_NAMES[] = {"instantiated", "initialization", "event", "continuous-time",
                                          "step", "terminated"};

typedef struct {
    /* what an FMU state holds: everything up to `phase` */
    double v[NVR];
    double time;
    /* the instance */
    Phase phase;
    int co_simulation;
    fmi3InstanceEnvironment env;
    fmi3LogMessageCallback log;
    char *name;
} Model;

#define MODEL_STATE_BYTES offsetof(Model, phase)

static void compute(Model *m);                /* the computed variables, from states and inputs */
static int settable(fmi3ValueReference vr);   /* whether fmi3SetFloat64 may set vr */
static double partial(fmi3ValueReference unknown, fmi3ValueReference known, const Model *m); /* d unknown/d known */
#ifdef SET_RULE
/* NULL when Float64 variable vr may be set in the instance's current mode (m->phase), else why not */
static const char *refuse_set(const Model *m, fmi3ValueReference vr);

/* the modes in which parameters of variability fixed and start values of states may be set */
static inline int before_initialization_ends(const Model *m) {
    return m->phase == PHASE_INSTANTIATED || m->phase == PHASE_INITIALIZATION;
}
#endif

/* -- logging, modes ----------------------------------------------------------------------------------- */

static void log_message(fmi3LogMessageCallback log, fmi3InstanceEnvironment env, fmi3Status status,
                        const char *fmt, va_list args) {
    if (log == NULL) return;
    char text[512];
    vsnprintf(text, sizeof text, fmt, args);
    log(env, status, status == fmi3OK ? "logEvents" : "logStatusError", text);
}

/* logs the message as an error of instance m and returns fmi3Error */
static fmi3Status fail(const Model *m, const char *fmt, ...) {
    va_list args;
    va_start(args, fmt);
    log_message(m->log, m->env, fmi3Error, fmt, args);
    va_end(args);
    return fmi3Error;
}

/* for fmi3_stubs.c: logs that the function is not offered and returns fmi3Error */
fmi3Status example_fmi3_not_offered(fmi3Instance instance, const char *function);
fmi3Status example_fmi3_not_offered(fmi3Instance instance, const char *function) {
    if (instance == NULL) return fmi3Error;
    return fail((const Model *)instance, "%s: not offered by this FMU", function);
}

static void log_before_instance(fmi3LogMessageCallback log, fmi3InstanceEnvironment env, const char *fmt, ...) {
    va_list args;
    va_start(args, fmt);
    log_message(log, env, fmi3Error, fmt, args);
    va_end(args);
}

#define BIT(phase) (1u << (phase))
#define ANY_PHASE 0xffffu

/* fmi3OK when function may be called now: in one of the modes of the mask, and for Model Exchange
 * (interface 'M'), Co-Simulation ('C') or either ('*'); else the error, logged */
static fmi3Status allowed(const Model *m, const char *function, unsigned phases, char interface) {
    if (interface == 'M' && m->co_simulation) return fail(m, "%s: a Model Exchange function, and this instance "
                                                             "is for Co-Simulation", function);
    if (interface == 'C' && !m->co_simulation) return fail(m, "%s: a Co-Simulation function, and this instance "
                                                              "is for Model Exchange", function);
    if (!(phases & BIT(m->phase))) return fail(m, "%s: not allowed in %s mode", function, PHASE_NAMES[m->phase]);
    return fmi3OK;
}

static Model *instantiate(fmi3String name, fmi3String token, int co_simulation, fmi3InstanceEnvironment env,
                          fmi3LogMessageCallback log) {
    if (token == NULL || strcmp(token, INSTANTIATION_TOKEN) != 0) {
        log_before_instance(log, env, "instantiate: the instantiation token %s is not this FMU's %s",
                            token ? token : "NULL", INSTANTIATION_TOKEN);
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
    m->co_simulation = co_simulation;
    m->env = env;
    m->log = log;
    m->phase = PHASE_INSTANTIATED;
    memcpy(m->v, START, sizeof(m->v));
    return m;
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage) {
    (void)resourcePath; (void)visible; (void)loggingOn;
#ifdef CO_SIMULATION
    (void)instanceName; (void)instantiationToken;
    log_before_instance(logMessage, instanceEnvironment, "fmi3InstantiateModelExchange: this FMU is for "
                                                         "Co-Simulation only");
    return NULL;
#else
    return instantiate(instanceName, instantiationToken, 0, instanceEnvironment, logMessage);
#endif
}

fmi3Instance fmi3InstantiateCoSimulation(fmi3String instanceName, fmi3String instantiationToken,
                                         fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                         fmi3Boolean eventModeUsed, fmi3Boolean earlyReturnAllowed,
                                         const fmi3ValueReference requiredIntermediateVariables[],
                                         size_t nRequiredIntermediateVariables,
                                         fmi3InstanceEnvironment instanceEnvironment,
                                         fmi3LogMessageCallback logMessage,
                                         fmi3IntermediateUpdateCallback intermediateUpdate) {
    (void)resourcePath; (void)visible; (void)loggingOn; (void)earlyReturnAllowed;
    (void)requiredIntermediateVariables; (void)nRequiredIntermediateVariables; (void)intermediateUpdate;
#ifdef CO_SIMULATION
    if (eventModeUsed) {
        log_before_instance(logMessage, instanceEnvironment, "fmi3InstantiateCoSimulation: this FMU has no event "
                                                             "mode (hasEventMode is false)");
        return NULL;
    }
    return instantiate(instanceName, instantiationToken, 1, instanceEnvironment, logMessage);
#else
    (void)instanceName; (void)instantiationToken; (void)eventModeUsed;
    log_before_instance(logMessage, instanceEnvironment, "fmi3InstantiateCoSimulation: this FMU is for Model "
                                                         "Exchange only");
    return NULL;
#endif
}

void fmi3FreeInstance(fmi3Instance instance) {
    Model *m = (Model *)instance;
    if (m == NULL) return;
    free(m->name);
    free(m);
}

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined, fmi3Float64 tolerance,
                                       fmi3Float64 startTime, fmi3Boolean stopTimeDefined, fmi3Float64 stopTime) {
    Model *m = (Model *)instance;
    (void)toleranceDefined; (void)tolerance; (void)stopTimeDefined; (void)stopTime;
    if (allowed(m, "fmi3EnterInitializationMode", BIT(PHASE_INSTANTIATED), '*') != fmi3OK) return fmi3Error;
    m->time = m->v[TIME_VR] = startTime;
    m->phase = PHASE_INITIALIZATION;
    return fmi3OK;
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance) {
    Model *m = (Model *)instance;
    if (allowed(m, "fmi3ExitInitializationMode", BIT(PHASE_INITIALIZATION), '*') != fmi3OK) return fmi3Error;
    m->phase = m->co_simulation ? PHASE_STEP : PHASE_EVENT;
    return fmi3OK;
}

fmi3Status fmi3EnterEventMode(fmi3Instance instance) {
    Model *m = (Model *)instance;
    if (allowed(m, "fmi3EnterEventMode", BIT(PHASE_CONTINUOUS), 'M') != fmi3OK) return fmi3Error;
    m->phase = PHASE_EVENT;
    return fmi3OK;
}

fmi3Status fmi3Terminate(fmi3Instance instance) {
    Model *m = (Model *)instance;
    unsigned from = BIT(PHASE_EVENT) | BIT(PHASE_CONTINUOUS) | BIT(PHASE_STEP);
    if (allowed(m, "fmi3Terminate", from, '*') != fmi3OK) return fmi3Error;
    m->phase = PHASE_TERMINATED;
    return fmi3OK;
}

fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean *discreteStatesNeedUpdate,
                                    fmi3Boolean *terminateSimulation,
                                    fmi3Boolean *nominalsOfContinuousStatesChanged,
                                    fmi3Boolean *valuesOfContinuousStatesChanged, fmi3Boolean *nextEventTimeDefined,
                                    fmi3Float64 *nextEventTime) {
    Model *m = (Model *)instance;
    if (allowed(m, "fmi3UpdateDiscreteStates", BIT(PHASE_EVENT), '*') != fmi3OK) return fmi3Error;
    *discreteStatesNeedUpdate = false; /* no discrete states */
    *terminateSimulation = false;
    *nominalsOfContinuousStatesChanged = false;
    *valuesOfContinuousStatesChanged = false;
    *nextEventTimeDefined = false;
    *nextEventTime = 0.0;
    return fmi3OK;
}

/* -- getting and setting variables -------------------------------------------------------------------- */

fmi3Status fmi3GetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, fmi3Float64 values[], size_t nValues) {
    Model *m = (Model *)instance;
    if (nValues != nValueReferences)
        return fail(m, "fmi3GetFloat64: %zu values for %zu scalar variables", nValues, nValueReferences);
    m->v[TIME_VR] = m->time;
    compute(m);
    for (size_t i = 0; i < nValueReferences; i++) {
        if (valueReferences[i] >= NVR)
            return fail(m, "fmi3GetFloat64: no Float64 variable has value reference %u", valueReferences[i]);
        values[i] = m->v[valueReferences[i]];
    }
    return fmi3OK;
}

fmi3Status fmi3SetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, const fmi3Float64 values[], size_t nValues) {
    Model *m = (Model *)instance;
    if (nValues != nValueReferences)
        return fail(m, "fmi3SetFloat64: %zu values for %zu scalar variables", nValues, nValueReferences);
    for (size_t i = 0; i < nValueReferences; i++) { /* all or none */
        fmi3ValueReference vr = valueReferences[i];
        if (vr >= NVR || vr == TIME_VR || !settable(vr))
            return fail(m, "fmi3SetFloat64: value reference %u is no Float64 variable that can be set", vr);
#ifdef SET_RULE
        const char *why = refuse_set(m, vr);
        if (why != NULL) return fail(m, "fmi3SetFloat64: %s (the FMU is in %s mode)", why, PHASE_NAMES[m->phase]);
#endif
    }
    for (size_t i = 0; i < nValueReferences; i++) m->v[valueReferences[i]] = values[i];
    return fmi3OK;
}

fmi3Status fmi3GetDirectionalDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[],
                                        size_t nUnknowns, const fmi3ValueReference knowns[], size_t nKnowns,
                                        const fmi3Float64 seed[], size_t nSeed, fmi3Float64 sensitivity[],
                                        size_t nSensitivity) {
    Model *m = (Model *)instance;
    if (nSeed != nKnowns || nSensitivity != nUnknowns)
        return fail(m, "fmi3GetDirectionalDerivative: %zu seeds for %zu knowns, %zu sensitivities for %zu "
                       "unknowns", nSeed, nKnowns, nSensitivity, nUnknowns);
    for (size_t i = 0; i < nUnknowns; i++) {
        sensitivity[i] = 0.0;
        for (size_t j = 0; j < nKnowns; j++) sensitivity[i] += partial(unknowns[i], knowns[j], m) * seed[j];
    }
    return fmi3OK;
}

/* -- FMU states --------------------------------------------------------------------------------------- */

/* a serialized FMU state: this tag and the state's size, then the state's bytes */
#define STATE_TAG 0x33534d46u /* "FMS3" */

fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    Model *m = (Model *)instance;
    if (*FMUState == NULL) *FMUState = malloc(MODEL_STATE_BYTES); /* else: one this FMU gave, to overwrite */
    if (*FMUState == NULL) return fail(m, "fmi3GetFMUState: out of memory");
    memcpy(*FMUState, m, MODEL_STATE_BYTES);
    return fmi3OK;
}

fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState FMUState) {
    Model *m = (Model *)instance;
    if (FMUState == NULL) return fail(m, "fmi3SetFMUState: no state given");
    memcpy(m, FMUState, MODEL_STATE_BYTES);
    return fmi3OK;
}

fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    (void)instance;
    if (FMUState != NULL) {
        free(*FMUState);
        *FMUState = NULL;
    }
    return fmi3OK;
}

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState FMUState, size_t *size) {
    (void)instance; (void)FMUState;
    *size = 2 * sizeof(uint32_t) + MODEL_STATE_BYTES;
    return fmi3OK;
}

fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState FMUState, fmi3Byte serializedState[],
                                 size_t size) {
    Model *m = (Model *)instance;
    uint32_t head[2] = {STATE_TAG, (uint32_t)MODEL_STATE_BYTES};
    if (FMUState == NULL || size < sizeof head + MODEL_STATE_BYTES)
        return fail(m, "fmi3SerializeFMUState: no state, or a buffer of %zu bytes is too small", size);
    memcpy(serializedState, head, sizeof head);
    memcpy(serializedState + sizeof head, FMUState, MODEL_STATE_BYTES);
    return fmi3OK;
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte serializedState[], size_t size,
                                   fmi3FMUState *FMUState) {
    Model *m = (Model *)instance;
    uint32_t head[2];
    if (size != sizeof head + MODEL_STATE_BYTES)
        return fail(m, "fmi3DeserializeFMUState: %zu bytes are no state of this FMU", size);
    memcpy(head, serializedState, sizeof head);
    if (head[0] != STATE_TAG || head[1] != MODEL_STATE_BYTES)
        return fail(m, "fmi3DeserializeFMUState: the bytes are no state of this FMU");
    if (*FMUState == NULL) *FMUState = malloc(MODEL_STATE_BYTES);
    if (*FMUState == NULL) return fail(m, "fmi3DeserializeFMUState: out of memory");
    memcpy(*FMUState, serializedState + sizeof head, MODEL_STATE_BYTES);
    return fmi3OK;
}

/* -- Model Exchange ----------------------------------------------------------------------------------- */

#define ME_PHASES (BIT(PHASE_INITIALIZATION) | BIT(PHASE_EVENT) | BIT(PHASE_CONTINUOUS) | BIT(PHASE_TERMINATED))

fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance instance) {
    Model *m = (Model *)instance;
    if (allowed(m, "fmi3EnterContinuousTimeMode", BIT(PHASE_EVENT), 'M') != fmi3OK) return fmi3Error;
    m->phase = PHASE_CONTINUOUS;
    return fmi3OK;
}

fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi3Boolean *enterEventMode, fmi3Boolean *terminateSimulation) {
    Model *m = (Model *)instance;
    (void)noSetFMUStatePriorToCurrentPoint;
    if (allowed(m, "fmi3CompletedIntegratorStep", BIT(PHASE_CONTINUOUS), 'M') != fmi3OK) return fmi3Error;
    *enterEventMode = false;
    *terminateSimulation = false;
    return fmi3OK;
}

fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time) {
    Model *m = (Model *)instance;
    if (allowed(m, "fmi3SetTime", BIT(PHASE_EVENT) | BIT(PHASE_CONTINUOUS), 'M') != fmi3OK) return fmi3Error;
    m->time = m->v[TIME_VR] = time;
    return fmi3OK;
}

fmi3Status fmi3SetContinuousStates(fmi3Instance instance, const fmi3Float64 continuousStates[],
                                   size_t nContinuousStates) {
    Model *m = (Model *)instance;
    if (allowed(m, "fmi3SetContinuousStates", BIT(PHASE_EVENT) | BIT(PHASE_CONTINUOUS), 'M') != fmi3OK)
        return fmi3Error;
    if (nContinuousStates != NX)
        return fail(m, "fmi3SetContinuousStates: %zu states given, the FMU has %d", nContinuousStates, NX);
    for (size_t i = 0; i < nContinuousStates; i++) m->v[STATES[i]] = continuousStates[i];
    return fmi3OK;
}

fmi3Status fmi3GetContinuousStates(fmi3Instance instance, fmi3Float64 continuousStates[],
                                   size_t nContinuousStates) {
    Model *m = (Model *)instance;
    if (allowed(m, "fmi3GetContinuousStates", ME_PHASES, 'M') != fmi3OK) return fmi3Error;
    if (nContinuousStates != NX)
        return fail(m, "fmi3GetContinuousStates: %zu states asked for, the FMU has %d", nContinuousStates, NX);
    for (size_t i = 0; i < nContinuousStates; i++) continuousStates[i] = m->v[STATES[i]];
    return fmi3OK;
}

fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance instance, fmi3Float64 derivatives[],
                                             size_t nContinuousStates) {
    Model *m = (Model *)instance;
    if (allowed(m, "fmi3GetContinuousStateDerivatives", ME_PHASES, 'M') != fmi3OK) return fmi3Error;
    if (nContinuousStates != NX)
        return fail(m, "fmi3GetContinuousStateDerivatives: %zu asked for, the FMU has %d states",
                    nContinuousStates, NX);
    compute(m);
    for (size_t i = 0; i < nContinuousStates; i++) derivatives[i] = m->v[DERIVS[i]];
    return fmi3OK;
}

fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance instance, fmi3Float64 nominals[],
                                             size_t nContinuousStates) {
    Model *m = (Model *)instance;
    if (allowed(m, "fmi3GetNominalsOfContinuousStates", ANY_PHASE, 'M') != fmi3OK) return fmi3Error;
    if (nContinuousStates != NX)
        return fail(m, "fmi3GetNominalsOfContinuousStates: %zu asked for, the FMU has %d states",
                    nContinuousStates, NX);
    for (size_t i = 0; i < nContinuousStates; i++) nominals[i] = 1.0;
    return fmi3OK;
}

fmi3Status fmi3GetEventIndicators(fmi3Instance instance, fmi3Float64 eventIndicators[], size_t nEventIndicators) {
    Model *m = (Model *)instance;
    (void)eventIndicators;
    if (allowed(m, "fmi3GetEventIndicators", ME_PHASES, 'M') != fmi3OK) return fmi3Error;
    if (nEventIndicators != 0)
        return fail(m, "fmi3GetEventIndicators: %zu asked for, the FMU has none", nEventIndicators);
    return fmi3OK;
}

fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t *nEventIndicators) {
    (void)instance;
    *nEventIndicators = 0;
    return fmi3OK;
}

fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t *nContinuousStates) {
    (void)instance;
    *nContinuousStates = NX;
    return fmi3OK;
}

/* -- Co-Simulation ------------------------------------------------------------------------------------ */

fmi3Status fmi3EnterStepMode(fmi3Instance instance) {
    return fail((Model *)instance, "fmi3EnterStepMode: this FMU has no event mode in Co-Simulation");
}

/* the state derivatives at time t for the states x */
static void derivatives_at(Model *m, double t, const double x[], double dx[]) {
    m->time = m->v[TIME_VR] = t;
    for (int i = 0; i < NX; i++) m->v[STATES[i]] = x[i];
    compute(m);
    for (int i = 0; i < NX; i++) dx[i] = m->v[DERIVS[i]];
}

fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint,
                      fmi3Float64 communicationStepSize, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                      fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation, fmi3Boolean *earlyReturn,
                      fmi3Float64 *lastSuccessfulTime) {
    Model *m = (Model *)instance;
    double t = currentCommunicationPoint, h = communicationStepSize;
    (void)noSetFMUStatePriorToCurrentPoint;
    if (allowed(m, "fmi3DoStep", BIT(PHASE_STEP), 'C') != fmi3OK) return fmi3Error;
    if (!(h >= 0.0)) return fail(m, "fmi3DoStep: step size %g", h);
    if (fabs(t - m->time) > 1e-9 * (1.0 + fabs(t)))
        return fail(m, "fmi3DoStep: the communication point %.17g is not the FMU's time %.17g", t, m->time);
    double x[NX > 0 ? NX : 1], k1[NX > 0 ? NX : 1], k2[NX > 0 ? NX : 1], k3[NX > 0 ? NX : 1], k4[NX > 0 ? NX : 1],
        y[NX > 0 ? NX : 1];
    long steps = (long)ceil(h / RK4_STEP - 1e-9);
    if (steps < 1) steps = 1;
    double dt = h / (double)steps;
    for (int i = 0; i < NX; i++) x[i] = m->v[STATES[i]];
    for (long k = 0; k < steps; k++) {
        double s = t + (double)k * dt;
        derivatives_at(m, s, x, k1);
        for (int i = 0; i < NX; i++) y[i] = x[i] + 0.5 * dt * k1[i];
        derivatives_at(m, s + 0.5 * dt, y, k2);
        for (int i = 0; i < NX; i++) y[i] = x[i] + 0.5 * dt * k2[i];
        derivatives_at(m, s + 0.5 * dt, y, k3);
        for (int i = 0; i < NX; i++) y[i] = x[i] + dt * k3[i];
        derivatives_at(m, s + dt, y, k4);
        for (int i = 0; i < NX; i++) x[i] += dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
    }
    for (int i = 0; i < NX; i++) m->v[STATES[i]] = x[i];
    m->time = m->v[TIME_VR] = t + h;
    compute(m);
    *eventHandlingNeeded = false;
    *terminateSimulation = false;
    *earlyReturn = false;
    *lastSuccessfulTime = m->time;
    return fmi3OK;
}

#endif
