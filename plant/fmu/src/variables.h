/*
 * Typed access to the model's variables by value reference, driven by the VARIABLES table
 * of config.h: type and causality checks, NaN rejection and range clamping live here, once,
 * for every model.
 */
#ifndef RBS_VARIABLES_H
#define RBS_VARIABLES_H

#include "model.h"

typedef enum { VT_REAL, VT_INTEGER, VT_BOOLEAN } VarType;
typedef enum { CAUS_PARAMETER, CAUS_CALCULATED, CAUS_INPUT, CAUS_OUTPUT } Causality;
typedef enum { VAR_FIXED, VAR_TUNABLE, VAR_CONTINUOUS, VAR_DISCRETE } Variability;

typedef struct {
    const char *name;
    VarType type;
    Causality causality;
    Variability variability;
    size_t offset;
    double min, max;
} VarInfo;

enum {
#define RBS_X_COUNT(type, causality, variability, name, start, min, max, unit, desc) VR_##name,
    VARIABLES(RBS_X_COUNT)
#undef RBS_X_COUNT
    VAR_COUNT
};

extern const VarInfo VARIABLE_INFO[VAR_COUNT];

/* Outcome of writing one value. */
typedef enum { SET_OK, SET_CLAMPED, SET_REJECTED } SetResult;

void var_set_start_values(ModelData *d);

/* Address of variable vr in d, or NULL when vr is unknown or not of the given type. */
void *var_address(ModelData *d, unsigned vr, VarType type);

/* Writes value to variable vr (known, of a matching type), clamping inputs to their range
 * and rejecting NaN, or out-of-range parameters; *msg explains anything but SET_OK. */
SetResult var_set_number(ModelData *d, unsigned vr, double value, const char **msg);

#endif
