/* fmistep.c: one communication step of an FMI 2.0 co-simulation FMU in one call, as
 * plant/instance.py's Plant.step makes it with ctypes: every input written (fmi2SetReal,
 * fmi2SetInteger, fmi2SetBoolean), fmi2DoStep, every output read. The functions, the
 * instance and the value buffers are the ones fmpy loaded and Plant allocated, given once
 * as addresses; a step then costs one Python call instead of six ctypes calls.
 *
 * Built by cosim/native.py at first use (plant/instance.py loads it); without it Plant.step
 * makes the same calls through ctypes. */
#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include <stddef.h>

typedef int (*transfer_fn)(void *, const unsigned int *, size_t, void *);
typedef int (*do_step_fn)(void *, double, double, int);

enum { MOVES = 6 };

typedef struct {
    transfer_fn fn;
    const unsigned int *refs;
    size_t n;
    void *values;
} Move;

typedef struct {
    PyObject_HEAD
    void *component;
    do_step_fn do_step;
    Move in[MOVES], out[MOVES];
    int n_in, n_out;
} StepperObject;

static int moves(PyObject *seq, Move *into, int *count) {
    if (!PyTuple_Check(seq) || PyTuple_GET_SIZE(seq) > MOVES) {
        PyErr_SetString(PyExc_TypeError, "a tuple of at most 6 (function, refs, n, values)");
        return -1;
    }
    *count = (int)PyTuple_GET_SIZE(seq);
    for (int i = 0; i < *count; i++) {
        unsigned long long fn, refs, values;
        Py_ssize_t n;
        if (!PyArg_ParseTuple(PyTuple_GET_ITEM(seq, i), "KKnK", &fn, &refs, &n, &values))
            return -1;
        if (!fn || !refs || !values || n <= 0) {
            PyErr_SetString(PyExc_ValueError, "a null address or an empty move");
            return -1;
        }
        into[i].fn = (transfer_fn)(uintptr_t)fn;
        into[i].refs = (const unsigned int *)(uintptr_t)refs;
        into[i].n = (size_t)n;
        into[i].values = (void *)(uintptr_t)values;
    }
    return 0;
}

/* Stepper(component, do_step, writes, reads): addresses, as ints */
static PyObject *Stepper_new(PyTypeObject *type, PyObject *args, PyObject *kw) {
    unsigned long long component, do_step;
    PyObject *writes, *reads;
    if (!PyArg_ParseTuple(args, "KKOO", &component, &do_step, &writes, &reads)) return NULL;
    if (!component || !do_step) {
        PyErr_SetString(PyExc_ValueError, "a null FMU instance or fmi2DoStep");
        return NULL;
    }
    StepperObject *self = (StepperObject *)type->tp_alloc(type, 0);
    if (self == NULL) return NULL;
    self->component = (void *)(uintptr_t)component;
    self->do_step = (do_step_fn)(uintptr_t)do_step;
    if (moves(writes, self->in, &self->n_in) < 0 || moves(reads, self->out, &self->n_out) < 0) {
        Py_DECREF(self);
        return NULL;
    }
    return (PyObject *)self;
}

/* step(t, h) -> -1 if every call succeeded, else the index of the first that failed
 * (status above fmi2Warning): the writes first, then fmi2DoStep, then the reads. */
static PyObject *Stepper_step(StepperObject *self, PyObject *const *args, Py_ssize_t nargs) {
    if (nargs != 2) {
        PyErr_SetString(PyExc_TypeError, "step(t, h)");
        return NULL;
    }
    double t = PyFloat_AsDouble(args[0]), h = PyFloat_AsDouble(args[1]);
    if (PyErr_Occurred()) return NULL;
    int failed = -1;
    for (int i = 0; i < self->n_in && failed < 0; i++) {
        Move *m = &self->in[i];
        if (m->fn(self->component, m->refs, m->n, m->values) > 1) failed = i;
    }
    if (failed < 0 && self->do_step(self->component, t, h, 1) > 1) failed = self->n_in;
    for (int i = 0; i < self->n_out && failed < 0; i++) {
        Move *m = &self->out[i];
        if (m->fn(self->component, m->refs, m->n, m->values) > 1) failed = self->n_in + 1 + i;
    }
    return PyLong_FromLong(failed);
}

static PyMethodDef Stepper_methods[] = {
    {"step", (PyCFunction)(void (*)(void))Stepper_step, METH_FASTCALL,
     "step(t, h): inputs written, one step from t, outputs read"},
    {NULL, NULL, 0, NULL},
};

static PyTypeObject StepperType = {
    PyVarObject_HEAD_INIT(NULL, 0).tp_name = "plant._fmistep.Stepper",
    .tp_basicsize = sizeof(StepperObject),
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "Stepper(component, do_step, writes, reads): an FMU's step in one call",
    .tp_methods = Stepper_methods,
    .tp_new = Stepper_new,
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_fmistep", "An FMI 2.0 communication step in one call.", -1, NULL,
};

PyMODINIT_FUNC PyInit__fmistep(void) {
    if (PyType_Ready(&StepperType) < 0) return NULL;
    PyObject *m = PyModule_Create(&module);
    if (m == NULL) return NULL;
    if (PyModule_AddObjectRef(m, "Stepper", (PyObject *)&StepperType) < 0) {
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
