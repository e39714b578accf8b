/* A position driven by a velocity input against an end stop, as an FMI 2.0 Model Exchange FMU with an event:
 *
 *     x' = u - contact * k * (x - 1)       contact = 1 while x > 1, switched at events only
 *     y  = x                                relative order 1: y' = x' depends on u
 *
 * The event indicator is x - 1; `contact` is a discrete state that changes only in the event iteration
 * (fmi2NewDiscreteStates), so the FMU needs `events = "at-steps"` in cosim_bus.fmi.
 * Value references: 0 x (= y), 1 der(x), 2 u, 3 k.
 */

#include <stdlib.h>
#include <string.h>

#include "fmi2.h"

#define GUID "{a3c9d2e4-51f7-4b1e-8e0d-0c05130a0a02}"
#define NVR 4

typedef struct {
    double v[NVR];
    double time;
    int contact;
} Model;

static void update(Model *m) { m->v[1] = m->v[2] - m->contact * m->v[3] * (m->v[0] - 1.0); }

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String resources,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible, fmi2Boolean logging) {
    (void)name; (void)resources; (void)visible; (void)logging; (void)functions;
    if (type != fmi2ModelExchange || guid == NULL || strcmp(guid, GUID) != 0) return NULL;
    Model *m = (Model *)calloc(1, sizeof(Model));
    if (m == NULL) return NULL;
    m->v[3] = 10.0; /* k */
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
    update(m);
    for (size_t i = 0; i < n; i++) {
        if (vr[i] >= NVR) return fmi2Error;
        value[i] = m->v[vr[i]];
    }
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real value[]) {
    Model *m = (Model *)c;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] >= NVR || vr[i] == 1) return fmi2Error;
        m->v[vr[i]] = value[i];
    }
    return fmi2OK;
}

fmi2Status fmi2EnterEventMode(fmi2Component c) { (void)c; return fmi2OK; }

fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *info) {
    Model *m = (Model *)c;
    memset(info, 0, sizeof(*info));
    m->contact = m->v[0] > 1.0;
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
    if (n != 1) return fmi2Error;
    ((Model *)c)->v[0] = x[0];
    return fmi2OK;
}

fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t n) {
    if (n != 1) return fmi2Error;
    x[0] = ((Model *)c)->v[0];
    return fmi2OK;
}

fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real dx[], size_t n) {
    Model *m = (Model *)c;
    if (n != 1) return fmi2Error;
    update(m);
    dx[0] = m->v[1];
    return fmi2OK;
}

fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real z[], size_t n) {
    if (n != 1) return fmi2Error;
    z[0] = ((Model *)c)->v[0] - 1.0;
    return fmi2OK;
}
