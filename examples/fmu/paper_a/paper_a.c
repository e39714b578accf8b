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
 * The FMI 2.0 types are in ../fmi2.h, the functions every example implements alike in ../fmi2_stubs.c.
 * Build with: python examples/fmu/build.py
 */

#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2.h"

#define GUID "{4f1e3b1c-8d2a-4c59-9a57-0c05130a0a01}"
#define NVR 6

typedef struct {
    double v[NVR]; /* by value reference; the derivatives are computed on every read */
    double time;
    fmi2CallbackFunctions cb;
} Model;

static void update(Model *m) {
    double x1 = m->v[0], x2 = m->v[1], x3 = m->v[3], u = m->v[5];
    m->v[2] = -x1 - x2 - x3 + tan(u);
    m->v[4] = x1 + x2;
}

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String resources,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible, fmi2Boolean logging) {
    (void)name; (void)resources; (void)visible; (void)logging;
    if (type != fmi2ModelExchange || guid == NULL || strcmp(guid, GUID) != 0 || functions == NULL)
        return NULL;
    Model *m = (Model *)calloc(1, sizeof(Model));
    if (m == NULL) return NULL;
    m->cb = *functions;
    m->v[0] = 1.0; m->v[1] = 1.0; m->v[3] = 1.0; m->v[5] = 0.0; /* start values */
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
        if (vr[i] >= NVR || vr[i] == 2 || vr[i] == 4) return fmi2Error; /* derivatives are not settable */
        m->v[vr[i]] = value[i];
    }
    return fmi2OK;
}

/* Model Exchange */
fmi2Status fmi2EnterEventMode(fmi2Component c) { (void)c; return fmi2OK; }
fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *info) {
    (void)c;
    memset(info, 0, sizeof(*info));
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
    if (n != 3) return fmi2Error;
    m->v[0] = x[0]; m->v[1] = x[1]; m->v[3] = x[2];
    return fmi2OK;
}

fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t n) {
    Model *m = (Model *)c;
    if (n != 3) return fmi2Error;
    x[0] = m->v[0]; x[1] = m->v[1]; x[2] = m->v[3];
    return fmi2OK;
}

fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real dx[], size_t n) {
    Model *m = (Model *)c;
    if (n != 3) return fmi2Error;
    update(m);
    dx[0] = m->v[1]; dx[1] = m->v[2]; dx[2] = m->v[4];
    return fmi2OK;
}

fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real z[], size_t n) {
    (void)c; (void)z; return n ? fmi2Error : fmi2OK;
}
