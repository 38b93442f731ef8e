/*
 * FMI 2.0 co-simulation entry points, model-agnostic: every call checks the instance state,
 * then hands over to the variable table (variables.c), the step driver (cosimulation.c) or
 * the model (model.h).
 */
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "instance.h"

#define CHECK(inst, fname, allowed)                                                      \
    do {                                                                                 \
        if ((inst) == NULL) return fmi2Error;                                            \
        if (!((inst)->state & (allowed))) {                                              \
            instance_log(inst, fmi2Error, "logStatusError",                              \
                         fname ": not allowed in the current state");                    \
            return fmi2Error;                                                            \
        }                                                                                \
    } while (0)

#define INITIALIZED (ST_INITIALIZATION | ST_STEP_COMPLETE | ST_TERMINATED | ST_ERROR)
#define SETTABLE (ST_INSTANTIATED | ST_INITIALIZATION | ST_STEP_COMPLETE)

void instance_log(Instance *inst, fmi2Status status, const char *category, const char *fmt, ...) {
    if (inst == NULL || inst->logger == NULL) return;
    if (status == fmi2OK && !inst->log_events) return;
    char message[512];
    va_list args;
    va_start(args, fmt);
    vsnprintf(message, sizeof message, fmt, args);
    va_end(args);
    /* the logger formats its message: pass ours through "%s" so that '%' stays literal */
    inst->logger(inst->environment, inst->name, status, category, "%s", message);
}

static fmi2Status fail(Instance *inst, fmi2Status status) {
    if (status >= fmi2Error) inst->state = ST_ERROR;
    return status;
}

static void refresh_outputs(Instance *inst) {
    if (!inst->outputs_stale) return;
    if (inst->state == ST_INITIALIZATION) model_initialize(&inst->data);
    else model_update_outputs(&inst->data);
    inst->outputs_stale = 0;
}

/* ---- inquiry, logging ------------------------------------------------------------- */

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }

const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    Instance *inst = (Instance *)c;
    CHECK(inst, "fmi2SetDebugLogging", ST_ANY);
    inst->log_events = loggingOn;
    for (size_t i = 0; loggingOn && i < nCategories; i++) {
        if (strcmp(categories[i], "logEvents") == 0 || strcmp(categories[i], "logStatusWarning") == 0 ||
            strcmp(categories[i], "logStatusError") == 0)
            continue;
        instance_log(inst, fmi2Warning, "logStatusWarning", "unknown log category '%s'", categories[i]);
    }
    return fmi2OK;
}

/* ---- creation and destruction ------------------------------------------------------- */

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn) {
    (void)fmuResourceLocation;
    (void)visible;
    if (functions == NULL || functions->logger == NULL) return NULL;
    const char *name = instanceName ? instanceName : "?";
    if (fmuType != fmi2CoSimulation) {
        functions->logger(functions->componentEnvironment, name, fmi2Error, "logStatusError",
                          "%s", "this FMU supports co-simulation only");
        return NULL;
    }
    if (fmuGUID == NULL || strcmp(fmuGUID, MODEL_GUID) != 0) {
        functions->logger(functions->componentEnvironment, name, fmi2Error, "logStatusError",
                          "%s", "GUID does not match this FMU's modelDescription.xml");
        return NULL;
    }
    fmi2CallbackAllocateMemory allocate = functions->allocateMemory ? functions->allocateMemory : calloc;
    fmi2CallbackFreeMemory release = functions->freeMemory ? functions->freeMemory : free;
    Instance *inst = allocate(1, sizeof(Instance));
    char *copy = allocate(strlen(name) + 1, 1);
    if (inst == NULL || copy == NULL) {
        if (inst) release(inst);
        if (copy) release(copy);
        return NULL;
    }
    strcpy(copy, name);
    inst->name = copy;
    inst->logger = functions->logger;
    inst->allocate = allocate;
    inst->release = release;
    inst->environment = functions->componentEnvironment;
    inst->log_events = loggingOn;
    inst->state = ST_INSTANTIATED;
    var_set_start_values(&inst->data);
    inst->outputs_stale = 1;
    return inst;
}

void fmi2FreeInstance(fmi2Component c) {
    Instance *inst = (Instance *)c;
    if (inst == NULL) return;
    fmi2CallbackFreeMemory release = inst->release;
    release(inst->name);
    release(inst);
}

/* ---- initialisation and termination ---------------------------------------------------- */

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    Instance *inst = (Instance *)c;
    CHECK(inst, "fmi2SetupExperiment", ST_INSTANTIATED);
    (void)toleranceDefined;
    (void)tolerance;
    (void)stopTimeDefined;
    (void)stopTime;
    inst->time = startTime;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    Instance *inst = (Instance *)c;
    CHECK(inst, "fmi2EnterInitializationMode", ST_INSTANTIATED);
    inst->state = ST_INITIALIZATION;
    inst->outputs_stale = 1;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    Instance *inst = (Instance *)c;
    CHECK(inst, "fmi2ExitInitializationMode", ST_INITIALIZATION);
    const char *problem = model_check_parameters(&inst->data);
    if (problem) {
        instance_log(inst, fmi2Error, "logStatusError", "inconsistent parameters: %s", problem);
        return fail(inst, fmi2Error);
    }
    model_initialize(&inst->data);
    inst->outputs_stale = 0;
    cosim_report_events(inst);
    inst->state = ST_STEP_COMPLETE;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c) {
    Instance *inst = (Instance *)c;
    CHECK(inst, "fmi2Terminate", ST_STEP_COMPLETE | ST_ERROR);
    inst->state = ST_TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c) {
    Instance *inst = (Instance *)c;
    CHECK(inst, "fmi2Reset", ST_ANY);
    memset(&inst->data, 0, sizeof inst->data);
    memset(inst->warnings, 0, sizeof inst->warnings);
    var_set_start_values(&inst->data);
    inst->state = ST_INSTANTIATED;
    inst->time = 0.0;
    inst->events_logged = 0;
    inst->outputs_stale = 1;
    return fmi2OK;
}

/* ---- getting and setting values --------------------------------------------------------- */

static fmi2Status unknown_vr(Instance *inst, const char *fname, fmi2ValueReference vr) {
    instance_log(inst, fmi2Error, "logStatusError", "%s: unknown value reference %u for this type",
                 fname, (unsigned)vr);
    return fail(inst, fmi2Error);
}

#define GETTER(fname, ftype, vtype, ctype)                                                    \
    fmi2Status fname(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,              \
                     ftype value[]) {                                                         \
        Instance *inst = (Instance *)c;                                                       \
        CHECK(inst, #fname, INITIALIZED);                                                     \
        refresh_outputs(inst);                                                                \
        for (size_t i = 0; i < nvr; i++) {                                                    \
            const ctype *p = var_address(&inst->data, vr[i], vtype);                          \
            if (p == NULL) return unknown_vr(inst, #fname, vr[i]);                            \
            value[i] = (ftype)*p;                                                             \
        }                                                                                     \
        return fmi2OK;                                                                        \
    }

GETTER(fmi2GetReal, fmi2Real, VT_REAL, double)
GETTER(fmi2GetInteger, fmi2Integer, VT_INTEGER, int)
GETTER(fmi2GetBoolean, fmi2Boolean, VT_BOOLEAN, int)

static fmi2Status set_one(Instance *inst, const char *fname, fmi2ValueReference vr, VarType type,
                          double value) {
    if (var_address(&inst->data, vr, type) == NULL) return unknown_vr(inst, fname, vr);
    const VarInfo *v = &VARIABLE_INFO[vr];
    int settable = v->causality == CAUS_INPUT ||
                   (v->causality == CAUS_PARAMETER &&
                    (inst->state != ST_STEP_COMPLETE || v->variability == VAR_TUNABLE));
    if (!settable) {
        instance_log(inst, fmi2Error, "logStatusError", "%s: %s cannot be set now", fname, v->name);
        return fmi2Error;
    }
    const char *msg;
    SetResult result = var_set_number(&inst->data, vr, value, &msg);
    inst->outputs_stale = 1;
    if (result == SET_OK) return fmi2OK;
    fmi2Status status = result == SET_REJECTED ? fmi2Error : fmi2Warning;
    if (status == fmi2Error || ++inst->warnings[vr] <= WARNINGS_PER_VARIABLE)
        instance_log(inst, status, status == fmi2Error ? "logStatusError" : "logStatusWarning",
                     "t = %g s: %s = %g: %s (range [%g, %g])%s", inst->time, v->name, value, msg, v->min,
                     v->max, inst->warnings[vr] == WARNINGS_PER_VARIABLE ? " (further ones not logged)" : "");
    return status;
}

#define SETTER(fname, ftype, vtype)                                                           \
    fmi2Status fname(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,              \
                     const ftype value[]) {                                                   \
        Instance *inst = (Instance *)c;                                                       \
        CHECK(inst, #fname, SETTABLE);                                                        \
        fmi2Status worst = fmi2OK;                                                            \
        for (size_t i = 0; i < nvr; i++) {                                                    \
            fmi2Status s = set_one(inst, #fname, vr[i], vtype, (double)value[i]);             \
            if (s > worst) worst = s;                                                         \
        }                                                                                     \
        return worst;                                                                         \
    }

SETTER(fmi2SetReal, fmi2Real, VT_REAL)
SETTER(fmi2SetInteger, fmi2Integer, VT_INTEGER)
SETTER(fmi2SetBoolean, fmi2Boolean, VT_BOOLEAN)

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         fmi2String value[]) {
    Instance *inst = (Instance *)c;
    CHECK(inst, "fmi2GetString", INITIALIZED);
    (void)value;
    return nvr == 0 ? fmi2OK : unknown_vr(inst, "fmi2GetString", vr[0]);
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         const fmi2String value[]) {
    Instance *inst = (Instance *)c;
    CHECK(inst, "fmi2SetString", SETTABLE);
    (void)value;
    return nvr == 0 ? fmi2OK : unknown_vr(inst, "fmi2SetString", vr[0]);
}

/* ---- FMU state: the instance is plain data, so a state is a copy of it --------------------- */

typedef struct {
    InstanceState state;
    double time;
    unsigned events_logged;
    ModelData data;
} Snapshot;

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    Instance *inst = (Instance *)c;
    CHECK(inst, "fmi2GetFMUstate", ST_ANY);
    Snapshot *snap = *FMUstate ? (Snapshot *)*FMUstate : inst->allocate(1, sizeof(Snapshot));
    if (snap == NULL) return fmi2Error;
    refresh_outputs(inst);
    snap->state = inst->state;
    snap->time = inst->time;
    snap->events_logged = inst->events_logged;
    snap->data = inst->data;
    *FMUstate = snap;
    return fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate) {
    Instance *inst = (Instance *)c;
    CHECK(inst, "fmi2SetFMUstate", ST_ANY);
    if (FMUstate == NULL) return fmi2Error;
    const Snapshot *snap = (const Snapshot *)FMUstate;
    inst->state = snap->state;
    inst->time = snap->time;
    inst->events_logged = snap->events_logged;
    inst->data = snap->data;
    inst->outputs_stale = 0;
    return fmi2OK;
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    Instance *inst = (Instance *)c;
    CHECK(inst, "fmi2FreeFMUstate", ST_ANY);
    if (FMUstate && *FMUstate) {
        inst->release(*FMUstate);
        *FMUstate = NULL;
    }
    return fmi2OK;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size) {
    Instance *inst = (Instance *)c;
    CHECK(inst, "fmi2SerializedFMUstateSize", ST_ANY);
    (void)FMUstate;
    *size = sizeof(Snapshot);
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte serializedState[],
                                 size_t size) {
    Instance *inst = (Instance *)c;
    CHECK(inst, "fmi2SerializeFMUstate", ST_ANY);
    if (FMUstate == NULL || size < sizeof(Snapshot)) return fmi2Error;
    memcpy(serializedState, FMUstate, sizeof(Snapshot));
    return fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[], size_t size,
                                   fmi2FMUstate *FMUstate) {
    Instance *inst = (Instance *)c;
    CHECK(inst, "fmi2DeSerializeFMUstate", ST_ANY);
    if (size != sizeof(Snapshot)) {
        instance_log(inst, fmi2Error, "logStatusError", "serialized state has %zu bytes, expected %zu",
                     size, sizeof(Snapshot));
        return fmi2Error;
    }
    Snapshot *snap = *FMUstate ? (Snapshot *)*FMUstate : inst->allocate(1, sizeof(Snapshot));
    if (snap == NULL) return fmi2Error;
    memcpy(snap, serializedState, sizeof(Snapshot));
    *FMUstate = snap;
    return fmi2OK;
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[],
                                        size_t nUnknown, const fmi2ValueReference vKnown_ref[],
                                        size_t nKnown, const fmi2Real dvKnown[], fmi2Real dvUnknown[]) {
    Instance *inst = (Instance *)c;
    (void)vUnknown_ref, (void)nUnknown, (void)vKnown_ref, (void)nKnown, (void)dvKnown, (void)dvUnknown;
    instance_log(inst, fmi2Error, "logStatusError", "fmi2GetDirectionalDerivative is not provided");
    return fmi2Error;
}

/* ---- co-simulation ------------------------------------------------------------------------ */

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    Instance *inst = (Instance *)c;
    (void)vr, (void)nvr, (void)order, (void)value;
    instance_log(inst, fmi2Error, "logStatusError", "input derivatives are not supported");
    return fmi2Error;
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[]) {
    Instance *inst = (Instance *)c;
    (void)vr, (void)nvr, (void)order, (void)value;
    instance_log(inst, fmi2Error, "logStatusError", "output derivatives are not supported");
    return fmi2Error;
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize, fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    Instance *inst = (Instance *)c;
    CHECK(inst, "fmi2DoStep", ST_STEP_COMPLETE);
    (void)noSetFMUStatePriorToCurrentPoint;
    return fail(inst, cosim_do_step(inst, currentCommunicationPoint, communicationStepSize));
}

fmi2Status fmi2CancelStep(fmi2Component c) {
    Instance *inst = (Instance *)c;
    CHECK(inst, "fmi2CancelStep", ST_STEP_COMPLETE);
    instance_log(inst, fmi2Error, "logStatusError", "fmi2CancelStep: steps are synchronous");
    return fmi2Error;
}

static fmi2Status no_status(Instance *inst, const char *fname) {
    instance_log(inst, fmi2Error, "logStatusError", "%s: steps are synchronous, no status pending",
                 fname);
    return fmi2Discard;
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    (void)s, (void)value;
    return no_status((Instance *)c, "fmi2GetStatus");
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    Instance *inst = (Instance *)c;
    if (inst && s == fmi2LastSuccessfulTime) {
        *value = inst->time;
        return fmi2OK;
    }
    return no_status(inst, "fmi2GetRealStatus");
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    (void)s, (void)value;
    return no_status((Instance *)c, "fmi2GetIntegerStatus");
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    (void)s, (void)value;
    return no_status((Instance *)c, "fmi2GetBooleanStatus");
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    (void)s, (void)value;
    return no_status((Instance *)c, "fmi2GetStringStatus");
}
