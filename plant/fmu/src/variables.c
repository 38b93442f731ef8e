#include "variables.h"

#define RBS_LO(x) ((x) == NOLIM ? -HUGE_VAL : (double)(x))
#define RBS_HI(x) ((double)(x))

const VarInfo VARIABLE_INFO[VAR_COUNT] = {
#define RBS_X_INFO(type, causality, variability, name, start, min, max, unit, desc) \
    {#name, VT_##type, CAUS_##causality, VAR_##variability, offsetof(ModelData, name), \
     RBS_LO(min), RBS_HI(max)},
    VARIABLES(RBS_X_INFO)
#undef RBS_X_INFO
};

void var_set_start_values(ModelData *d) {
#define RBS_X_START(type, causality, variability, name, start, min, max, unit, desc) \
    d->name = (RBS_CTYPE_##type)(start);
    VARIABLES(RBS_X_START)
#undef RBS_X_START
}

void *var_address(ModelData *d, unsigned vr, VarType type) {
    if (vr >= VAR_COUNT || VARIABLE_INFO[vr].type != type) return NULL;
    return (char *)d + VARIABLE_INFO[vr].offset;
}

SetResult var_set_number(ModelData *d, unsigned vr, double value, const char **msg) {
    const VarInfo *v = &VARIABLE_INFO[vr];
    void *p = (char *)d + v->offset;
    SetResult result = SET_OK;
    *msg = NULL;
    if (isnan(value)) {
        *msg = "NaN rejected, previous value kept";
        return SET_REJECTED;
    }
    if (v->type != VT_BOOLEAN && (value < v->min || value > v->max)) {
        if (v->causality != CAUS_INPUT) {
            *msg = "outside the range, rejected";
            return SET_REJECTED;
        }
        value = value < v->min ? v->min : v->max;
        *msg = "outside the range, clamped";
        result = SET_CLAMPED;
    }
    switch (v->type) {
    case VT_REAL: *(double *)p = value; break;
    case VT_INTEGER: *(int *)p = (int)value; break;
    case VT_BOOLEAN: *(int *)p = value != 0.0; break;
    }
    return result;
}
