/*
 * The co-simulation driver: a communication step of any length is split into equal fixed
 * internal steps no longer than the model's sub-step, and the model time is set from the
 * communication point the importer gives, so that t0 + k h carries no drift.
 */
#include "instance.h"

static const char *const EVENT_TEXT[MODEL_EVENT_COUNT] = {
#define RBS_X_EVENT_TEXT(bit, text) text,
    MODEL_EVENTS(RBS_X_EVENT_TEXT)
#undef RBS_X_EVENT_TEXT
};

void cosim_report_events(Instance *inst) {
    unsigned fresh = inst->data.events & ~inst->events_logged;
    for (int i = 0; i < MODEL_EVENT_COUNT; i++)
        if (fresh & (1u << i))
            instance_log(inst, fmi2Warning, "logStatusWarning", "t = %g s: %s", inst->time,
                         EVENT_TEXT[i]);
    inst->events_logged |= fresh;
    inst->data.events = 0;
}

fmi2Status cosim_do_step(Instance *inst, double t, double h) {
    double tolerance = 1e-9 * (fabs(inst->time) > 1.0 ? fabs(inst->time) : 1.0);
    if (!(h > 0.0) || !isfinite(h)) {
        instance_log(inst, fmi2Error, "logStatusError", "fmi2DoStep: step size %g is not positive", h);
        return fmi2Error;
    }
    if (fabs(t - inst->time) > tolerance) {
        instance_log(inst, fmi2Error, "logStatusError",
                     "fmi2DoStep: communication point %.17g differs from the FMU time %.17g", t,
                     inst->time);
        return fmi2Error;
    }
    double sub = MODEL_SUBSTEP(&inst->data);
    long n = (long)ceil(h / sub - 1e-9);
    if (n < 1) n = 1;
    double dt = h / (double)n;
    for (long i = 0; i < n; i++) model_substep(&inst->data, dt);
    model_update_outputs(&inst->data);
    inst->outputs_stale = 0;
    inst->time = t + h;
    cosim_report_events(inst);
    return fmi2OK;
}
