/* The model-specific FMI 2.0 Model Exchange functions, written once for the example FMUs of this folder.
 *
 * A model defines, before including this file:
 *   GUID            its guid (as in modelDescription.xml)
 *   NVR             number of value references: every Real variable is m->v[vr]
 *   NX              number of continuous states, NZ number of event indicators (0: none)
 *   STATES, DERIVS  static const unsigned arrays of NX value references: the states and their derivatives
 *   START           static const double array of NVR start values
 *   NI, START_I     optionally: Integer variables (m->i[vr]) and their start values; NB, START_B Booleans
 * and, after it, the functions declared below: the equations (derivatives and other computed variables
 * from the states and inputs), their partial derivatives (for fmi2GetDirectionalDerivative), which value
 * references may be set, the discrete-state update of the event iteration, and the event indicators.
 * `mode` is the model's one discrete state, changed only by update_discrete.
 */

#ifndef COSIM_EXAMPLE_FMI2_MODEL_H
#define COSIM_EXAMPLE_FMI2_MODEL_H

#include <stdlib.h>
#include <string.h>

#include "fmi2.h"

#ifndef NI
#define NI 0
#endif
#ifndef NB
#define NB 0
#endif

typedef struct {
    double v[NVR];
    int i[NI > 0 ? NI : 1]; /* Integer variables, by value reference */
    int b[NB > 0 ? NB : 1]; /* Boolean variables, by value reference */
    double time;
    int mode;
} Model;

static void compute(Model *m);                /* the computed variables, from states, inputs and mode */
static int settable(fmi2ValueReference vr);   /* whether fmi2SetReal may set vr */
static void update_discrete(Model *m);        /* the event iteration's update of mode */
static void indicators(const Model *m, double z[]);
static double partial(fmi2ValueReference unknown, fmi2ValueReference known, const Model *m); /* d unknown/d known */

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String resources,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible, fmi2Boolean logging) {
    (void)name; (void)resources; (void)visible; (void)logging;
    if (type != fmi2ModelExchange || guid == NULL || strcmp(guid, GUID) != 0 || functions == NULL) return NULL;
    Model *m = (Model *)calloc(1, sizeof(Model));
    if (m == NULL) return NULL;
    memcpy(m->v, START, sizeof(m->v));
#if NI > 0
    memcpy(m->i, START_I, sizeof(m->i));
#endif
#if NB > 0
    memcpy(m->b, START_B, sizeof(m->b));
#endif
    return m;
}

void fmi2FreeInstance(fmi2Component c) { free(c); }

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tolDefined, fmi2Real tol, fmi2Real start,
                               fmi2Boolean stopDefined, fmi2Real stop) {
    (void)tolDefined; (void)tol; (void)stopDefined; (void)stop;
    ((Model *)c)->time = start;
    return fmi2OK;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real value[]) {
    Model *m = (Model *)c;
    compute(m);
    for (size_t i = 0; i < n; i++) {
        if (vr[i] >= NVR) return fmi2Error;
        value[i] = m->v[vr[i]];
    }
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real value[]) {
    Model *m = (Model *)c;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] >= NVR || !settable(vr[i])) return fmi2Error;
        m->v[vr[i]] = value[i];
    }
    return fmi2OK;
}

static fmi2Status get_ints(const int *from, size_t size, const fmi2ValueReference vr[], size_t n, int out[]) {
    for (size_t k = 0; k < n; k++) {
        if (vr[k] >= size) return fmi2Error;
        out[k] = from[vr[k]];
    }
    return fmi2OK;
}

static fmi2Status set_ints(int *to, size_t size, const fmi2ValueReference vr[], size_t n, const int in[]) {
    for (size_t k = 0; k < n; k++) {
        if (vr[k] >= size) return fmi2Error;
        to[vr[k]] = in[k];
    }
    return fmi2OK;
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer v[]) {
    return get_ints(((Model *)c)->i, NI, vr, n, v);
}
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer v[]) {
    return set_ints(((Model *)c)->i, NI, vr, n, v);
}
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean v[]) {
    return get_ints(((Model *)c)->b, NB, vr, n, v);
}
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean v[]) {
    return set_ints(((Model *)c)->b, NB, vr, n, v);
}

fmi2Status fmi2EnterEventMode(fmi2Component c) { (void)c; return fmi2OK; }

fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *info) {
    memset(info, 0, sizeof(*info));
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
    if (n != NX) return fmi2Error;
    for (size_t i = 0; i < n; i++) m->v[STATES[i]] = x[i];
    return fmi2OK;
}

fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t n) {
    Model *m = (Model *)c;
    if (n != NX) return fmi2Error;
    for (size_t i = 0; i < n; i++) x[i] = m->v[STATES[i]];
    return fmi2OK;
}

fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real dx[], size_t n) {
    Model *m = (Model *)c;
    if (n != NX) return fmi2Error;
    compute(m);
    for (size_t i = 0; i < n; i++) dx[i] = m->v[DERIVS[i]];
    return fmi2OK;
}

fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real z[], size_t n) {
    if (n != NZ) return fmi2Error;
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

#endif
