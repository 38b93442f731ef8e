/*
 * One FMU instance: the FMI bookkeeping around a ModelData. Model-agnostic.
 */
#ifndef RBS_INSTANCE_H
#define RBS_INSTANCE_H

#include "fmi2Functions.h"
#include "variables.h"

typedef enum {
    ST_INSTANTIATED = 1 << 0,
    ST_INITIALIZATION = 1 << 1,
    ST_STEP_COMPLETE = 1 << 2,
    ST_TERMINATED = 1 << 3,
    ST_ERROR = 1 << 4,
} InstanceState;

#define ST_ANY (ST_INSTANTIATED | ST_INITIALIZATION | ST_STEP_COMPLETE | ST_TERMINATED | ST_ERROR)

/* Warnings about one variable are logged this many times, then counted silently. */
#define WARNINGS_PER_VARIABLE 10

typedef struct {
    char *name;
    fmi2CallbackLogger logger;
    fmi2CallbackAllocateMemory allocate;
    fmi2CallbackFreeMemory release;
    fmi2ComponentEnvironment environment;
    int log_events;          /* debug logging of events switched on */
    InstanceState state;
    double time;             /* current communication point */
    int outputs_stale;       /* inputs or parameters changed since the outputs were computed */
    unsigned events_logged;  /* MODEL_EVENTS already reported */
    unsigned warnings[VAR_COUNT];
    ModelData data;
} Instance;

/* Logs through the importer's logger; events only when debug logging is on. */
void instance_log(Instance *inst, fmi2Status status, const char *category, const char *fmt, ...)
#if defined(__GNUC__)
    __attribute__((format(printf, 4, 5)))
#endif
    ;

/* Advances the instance from its current time by h (fixed internal sub-steps). */
fmi2Status cosim_do_step(Instance *inst, double t, double h);

/* Reports model events raised since the last call, each kind once. */
void cosim_report_events(Instance *inst);

#endif
