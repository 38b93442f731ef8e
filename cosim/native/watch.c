/* watch.c: the bus monitor's work on each frame: counted under its message, and its alive
 * counter checked against the message's last (diagnosis/online/monitor.py's `_Watch` is the
 * Python reference, bit for bit). A Watch is called as a node's on_frame(tick, frame,
 * values); a Port given one as its on_frame calls it here, without a Python call. A counter
 * that is not the last plus one (modulo 256) calls jump(tick, stream, last, counter), once a
 * stream a window while armed. */
#include "kernel.h"

#include <stdlib.h>

typedef struct {
    PyObject_HEAD
    PyObject *std, *ext; /* dicts: standard / extended ID -> stream number */
    PyObject *jump;
    Py_ssize_t n;
    long long *count;
    int *last; /* the last counter, -1 before the first */
    int *byte; /* the counter's byte, -1 without one */
    Py_ssize_t *length;
    char *flagged;
    long long first; /* the tick of the first frame of a stream, -1 before */
    int armed;
} WatchObject;

static int Watch_traverse(WatchObject *self, visitproc visit, void *arg) {
    Py_VISIT(self->std);
    Py_VISIT(self->ext);
    Py_VISIT(self->jump);
    return 0;
}

static int Watch_clear(WatchObject *self) {
    Py_CLEAR(self->std);
    Py_CLEAR(self->ext);
    Py_CLEAR(self->jump);
    return 0;
}

static void Watch_dealloc(WatchObject *self) {
    PyObject_GC_UnTrack(self);
    Watch_clear(self);
    free(self->count);
    free(self->last);
    free(self->byte);
    free(self->length);
    free(self->flagged);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

/* Watch(std, ext, bytes, lengths, armed, jump): bytes and lengths a tuple of ints a stream */
static PyObject *Watch_new(PyTypeObject *type, PyObject *args, PyObject *kw) {
    PyObject *std, *ext, *bytes, *lengths, *jump;
    int armed;
    if (!PyArg_ParseTuple(args, "O!O!O!O!pO", &PyDict_Type, &std, &PyDict_Type, &ext,
                          &PyTuple_Type, &bytes, &PyTuple_Type, &lengths, &armed, &jump))
        return NULL;
    Py_ssize_t n = PyTuple_GET_SIZE(bytes);
    if (PyTuple_GET_SIZE(lengths) != n) {
        PyErr_SetString(PyExc_ValueError, "Watch: a byte and a length a stream");
        return NULL;
    }
    WatchObject *self = (WatchObject *)type->tp_alloc(type, 0);
    if (self == NULL) return NULL;
    self->n = n;
    self->count = calloc(n + 1, sizeof(long long));
    self->last = calloc(n + 1, sizeof(int));
    self->byte = calloc(n + 1, sizeof(int));
    self->length = calloc(n + 1, sizeof(Py_ssize_t));
    self->flagged = calloc(n + 1, 1);
    self->std = Py_NewRef(std);
    self->ext = Py_NewRef(ext);
    self->jump = Py_NewRef(jump);
    self->first = -1;
    self->armed = armed;
    if (!self->count || !self->last || !self->byte || !self->length || !self->flagged) {
        Py_DECREF(self);
        return PyErr_NoMemory();
    }
    for (Py_ssize_t i = 0; i < n; i++) {
        self->last[i] = -1;
        self->byte[i] = (int)PyLong_AsLong(PyTuple_GET_ITEM(bytes, i));
        self->length[i] = PyLong_AsSsize_t(PyTuple_GET_ITEM(lengths, i));
    }
    if (PyErr_Occurred()) {
        Py_DECREF(self);
        return NULL;
    }
    return (PyObject *)self;
}

int watch_take(PyObject *watch, PyObject *tick, FrameView *v) {
    WatchObject *w = (WatchObject *)watch;
    PyObject *found = PyDict_GetItemWithError(v->extended ? w->ext : w->std, v->arbitration_id);
    if (found == NULL) return PyErr_Occurred() ? -1 : 0;
    Py_ssize_t i = PyLong_AsSsize_t(found);
    if (i < 0 || i >= w->n) {
        if (!PyErr_Occurred()) PyErr_SetString(PyExc_IndexError, "Watch: no such stream");
        return -1;
    }
    w->count[i]++;
    if (w->first < 0) {
        w->first = PyLong_AsLongLong(tick);
        if (w->first == -1 && PyErr_Occurred()) return -1;
    }
    if (w->byte[i] < 0) return 0;
    Py_buffer b;
    if (data_bytes(v->data, &b) < 0) return -1;
    int counter = -1;
    if (b.len >= w->length[i] && w->byte[i] < b.len)
        counter = ((unsigned char *)b.buf)[w->byte[i]];
    PyBuffer_Release(&b);
    if (counter < 0) return 0;
    int last = w->last[i];
    w->last[i] = counter;
    if (last < 0 || counter == ((last + 1) & 0xFF) || !w->armed || w->flagged[i]) return 0;
    w->flagged[i] = 1;
    PyObject *r = PyObject_CallFunction(w->jump, "Onii", tick, i, last, counter);
    Py_XDECREF(r);
    return r == NULL ? -1 : 0;
}

static PyObject *Watch_call(PyObject *self, PyObject *args, PyObject *kw) {
    PyObject *tick, *frame, *values = Py_None;
    if (!PyArg_ParseTuple(args, "OO|O", &tick, &frame, &values)) return NULL;
    FrameView v;
    if (frame_view(frame, &v) < 0) return NULL;
    int r = watch_take(self, tick, &v);
    frame_release(&v);
    if (r < 0) return NULL;
    Py_RETURN_NONE;
}

static PyObject *counts_of(WatchObject *w) {
    PyObject *out = PyList_New(w->n);
    if (out == NULL) return NULL;
    for (Py_ssize_t i = 0; i < w->n; i++) {
        PyObject *c = PyLong_FromLongLong(w->count[i]);
        if (c == NULL) {
            Py_DECREF(out);
            return NULL;
        }
        PyList_SET_ITEM(out, i, c);
    }
    return out;
}

static PyObject *Watch_counts(WatchObject *self, PyObject *unused) { return counts_of(self); }

static PyObject *Watch_close(WatchObject *self, PyObject *unused) {
    PyObject *out = counts_of(self);
    if (out == NULL) return NULL;
    for (Py_ssize_t i = 0; i < self->n; i++) {
        self->count[i] = 0;
        self->flagged[i] = 0;
    }
    return out;
}

static PyObject *Watch_get_first(WatchObject *self, void *closure) {
    if (self->first < 0) Py_RETURN_NONE;
    return PyLong_FromLongLong(self->first);
}

static PyMethodDef Watch_methods[] = {
    {"counts", (PyCFunction)Watch_counts, METH_NOARGS, "counts(): the frames of each stream"},
    {"close", (PyCFunction)Watch_close, METH_NOARGS,
     "close(): the counts of the window, then a new window (counts and alarms reset)"},
    {NULL, NULL, 0, NULL},
};

static PyGetSetDef Watch_getset[] = {
    {"first", (getter)Watch_get_first, NULL, "the tick of the first frame counted, or None",
     NULL},
    {NULL, NULL, NULL, NULL, NULL},
};

PyTypeObject WatchType = {
    PyVarObject_HEAD_INIT(NULL, 0).tp_name = "cosim._kernel.Watch",
    .tp_basicsize = sizeof(WatchObject),
    .tp_dealloc = (destructor)Watch_dealloc,
    .tp_traverse = (traverseproc)Watch_traverse,
    .tp_clear = (inquiry)Watch_clear,
    .tp_call = Watch_call,
    .tp_flags = Py_TPFLAGS_DEFAULT | Py_TPFLAGS_HAVE_GC,
    .tp_doc = "Watch(std, ext, bytes, lengths, armed, jump): the bus monitor's frame counts "
              "and alive-counter checks",
    .tp_methods = Watch_methods,
    .tp_getset = Watch_getset,
    .tp_new = Watch_new,
};
