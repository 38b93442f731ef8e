/*
 * The contract between the model-agnostic FMI 2.0 layer (fmi2Functions.c, cosimulation.c)
 * and one model (config.h, model.c).
 *
 * A model provides, in config.h:
 *   MODEL_IDENTIFIER, MODEL_GUID        strings, as in modelDescription.xml
 *   VARIABLES(X)                        the variable table, one X(...) per variable:
 *       X(TYPE, CAUSALITY, VARIABILITY, name, start, min, max, "unit", "description")
 *       TYPE        REAL | INTEGER | BOOLEAN
 *       CAUSALITY   PARAMETER | CALCULATED | INPUT | OUTPUT
 *       VARIABILITY FIXED | TUNABLE | CONTINUOUS | DISCRETE
 *       min / max   a number, or NOLIM for none
 *     The value reference of a variable is its position in the table (0, 1, ...).
 *     The build generates modelDescription.xml from this same table, so the two never drift.
 *   ModelState                          the struct of internal states
 *   MODEL_SUBSTEP(d)                    the fixed internal step, in seconds
 *   MODEL_EVENTS(X)                     X(bit_name, "text") for each warning the model can raise
 *
 * and, in model.c, the functions declared below.
 */
#ifndef RBS_MODEL_H
#define RBS_MODEL_H

#include <math.h>
#include <stddef.h>

#define NOLIM HUGE_VAL

#include "config.h"

#define RBS_CTYPE_REAL double
#define RBS_CTYPE_INTEGER int
#define RBS_CTYPE_BOOLEAN int

typedef struct {
#define RBS_X_FIELD(type, causality, variability, name, start, min, max, unit, desc) \
    RBS_CTYPE_##type name;
    VARIABLES(RBS_X_FIELD)
#undef RBS_X_FIELD
    ModelState s;
    unsigned events; /* bit set of MODEL_EVENTS raised since the layer last reported them */
} ModelData;

/* One bit per model event, in the order of MODEL_EVENTS. */
enum {
#define RBS_X_EVENT_INDEX(bit, text) bit##_INDEX,
    MODEL_EVENTS(RBS_X_EVENT_INDEX)
#undef RBS_X_EVENT_INDEX
    MODEL_EVENT_COUNT
};
#define MODEL_EVENT(bit) (1u << bit##_INDEX)

/* Returns NULL when the parameters are consistent, else a message naming the first bad one. */
const char *model_check_parameters(const ModelData *d);

/* Sets calculated parameters and initial states from the parameters, then the outputs. */
void model_initialize(ModelData *d);

/* Advances the states by one internal step of h seconds, inputs held. */
void model_substep(ModelData *d, double h);

/* Computes every output from the states and the current inputs. */
void model_update_outputs(ModelData *d);

#endif
