/* codec.c: a DBC message whose signals are little-endian integers on byte boundaries,
 * encoded and decoded as cosim/codec.py's compiled FrameCodec functions do, bit for bit.
 *
 * encode: each value (missing: 0.0) saturated to its signal's physical range (NaN: 0.0),
 * raw = round((v - offset) / scale) with Python's round (ties to even), clamped to the raw
 * range where the Python code clamps, packed little-endian. decode: raw * scale + offset as
 * a float, or the raw integer itself for a signal of scale 1 and offset 0. Values that are
 * not floats or exact small integers, and mappings that are not dicts, go to the Python
 * encoder, which is the reference. */
#include "kernel.h"

#include <math.h>
#include <string.h>

typedef struct {
    PyObject *name; /* interned */
    int size;       /* bytes: 1, 2 or 4 */
    int is_signed;
    int pos; /* byte offset in the frame */
    double scale, offset, lo, hi, raw_lo, raw_hi;
    int integer; /* decoded as the raw int */
    int clamp;   /* the raw value is clamped to its range (else out of range: Python's error) */
} Signal;

typedef struct {
    PyObject_HEAD
    PyObject *message; /* its name, for errors */
    Py_ssize_t length;
    Py_ssize_t n;
    Signal *sig;
    PyObject *slow; /* the Python encoder */
} CodecObject;

static void Codec_dealloc(CodecObject *self) {
    for (Py_ssize_t i = 0; i < self->n; i++) Py_XDECREF(self->sig[i].name);
    PyMem_Free(self->sig);
    Py_XDECREF(self->message);
    Py_XDECREF(self->slow);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

static int parse_signal(PyObject *item, Signal *s, Py_ssize_t length) {
    PyObject *name;
    if (!PyArg_ParseTuple(item, "Uiiiddddddpp", &name, &s->size, &s->is_signed, &s->pos,
                          &s->scale, &s->offset, &s->lo, &s->hi, &s->raw_lo, &s->raw_hi,
                          &s->integer, &s->clamp))
        return -1;
    if (!(s->size == 1 || s->size == 2 || s->size == 4) || s->pos < 0 ||
        s->pos + s->size > length) {
        PyErr_SetString(PyExc_ValueError, "a signal outside its frame");
        return -1;
    }
    Py_INCREF(name);
    PyUnicode_InternInPlace(&name);
    s->name = name;
    return 0;
}

static PyObject *Codec_new(PyTypeObject *type, PyObject *args, PyObject *kw) {
    PyObject *message, *signals, *slow;
    Py_ssize_t length;
    if (!PyArg_ParseTuple(args, "UnO!O", &message, &length, &PyTuple_Type, &signals, &slow))
        return NULL;
    if (length < 0 || length > 64) {
        PyErr_SetString(PyExc_ValueError, "a frame of 0..64 bytes");
        return NULL;
    }
    CodecObject *self = (CodecObject *)type->tp_alloc(type, 0);
    if (self == NULL) return NULL;
    Py_INCREF(message);
    self->message = message;
    Py_INCREF(slow);
    self->slow = slow;
    self->length = length;
    Py_ssize_t n = PyTuple_GET_SIZE(signals);
    self->sig = PyMem_Calloc(n ? n : 1, sizeof(Signal));
    if (self->sig == NULL) {
        Py_DECREF(self);
        return PyErr_NoMemory();
    }
    for (Py_ssize_t i = 0; i < n; i++) {
        if (parse_signal(PyTuple_GET_ITEM(signals, i), &self->sig[i], length) < 0) {
            Py_DECREF(self);
            return NULL;
        }
        self->n = i + 1;
    }
    return (PyObject *)self;
}

/* A value as a double: 1 done, 0 not a kind this code takes, -1 an error. Python compares
 * and subtracts an int exactly as its float where it has one (|x| <= 2^53). */
static int as_double(PyObject *v, double *d) {
    if (PyFloat_Check(v)) {
        *d = PyFloat_AS_DOUBLE(v);
        return 1;
    }
    if (PyLong_Check(v)) {
        int overflow;
        long long x = PyLong_AsLongLongAndOverflow(v, &overflow);
        if (x == -1 && PyErr_Occurred()) return -1;
        if (overflow || x > (1LL << 53) || x < -(1LL << 53)) return 0;
        *d = (double)x;
        return 1;
    }
    return 0;
}

/* Python's round() of a float to an integral value: ties to even (float.__round__). */
static double round_even(double x) {
    double r = round(x);
    if (fabs(x - r) == 0.5) r = 2.0 * round(x / 2.0);
    return r;
}

static void put(unsigned char *p, int size, long long x) {
    unsigned long long u = (unsigned long long)x;
    for (int b = 0; b < size; b++) p[b] = (unsigned char)(u >> (8 * b));
}

static long long get(const unsigned char *p, int size, int is_signed) {
    unsigned long long u = 0;
    for (int b = 0; b < size; b++) u |= (unsigned long long)p[b] << (8 * b);
    if (is_signed && (u >> (8 * size - 1)) & 1) return (long long)u - (1LL << (8 * size));
    return (long long)u;
}

int codec_pack(PyObject *codec, PyObject *values, unsigned char *buf) {
    CodecObject *self = (CodecObject *)codec;
    if (!PyDict_CheckExact(values)) return 0;
    memset(buf, 0, self->length);
    for (Py_ssize_t i = 0; i < self->n; i++) {
        Signal *s = &self->sig[i];
        double d = 0.0;
        PyObject *v = PyDict_GetItemWithError(values, s->name);
        if (v != NULL) {
            int ok = as_double(v, &d);
            if (ok <= 0) return ok;
        } else if (PyErr_Occurred()) {
            return -1;
        }
        if (!(s->lo <= d && d <= s->hi)) d = d < s->lo ? s->lo : (d > s->hi ? s->hi : 0.0);
        double r = round_even((d - s->offset) / s->scale);
        if (r < s->raw_lo || r > s->raw_hi) {
            if (!s->clamp) return 0; /* the Python code raises here: let it */
            r = r < s->raw_lo ? s->raw_lo : s->raw_hi;
        }
        put(buf + s->pos, s->size, (long long)r);
    }
    return 1;
}

Py_ssize_t codec_length(PyObject *codec) { return ((CodecObject *)codec)->length; }

PyObject *codec_slow_encoder(PyObject *codec) { return ((CodecObject *)codec)->slow; }

static PyObject *Codec_encode(CodecObject *self, PyObject *values) {
    unsigned char buf[64];
    int ok = codec_pack((PyObject *)self, values, buf);
    if (ok < 0) return NULL;
    if (ok == 0) return PyObject_CallOneArg(self->slow, values);
    return PyBytes_FromStringAndSize((const char *)buf, self->length);
}

static PyObject *value_of(const Signal *s, const unsigned char *data) {
    long long x = get(data + s->pos, s->size, s->is_signed);
    if (s->integer) return PyLong_FromLongLong(x);
    return PyFloat_FromDouble((double)x * s->scale + s->offset);
}

static int short_frame(CodecObject *self, Py_ssize_t n) {
    PyErr_Format(PyExc_ValueError, "%U: %zd data bytes, the DBC says %zd", self->message, n,
                 self->length);
    return -1;
}

int codec_decode_into(PyObject *codec, const unsigned char *data, Py_ssize_t n,
                      PyObject *values) {
    CodecObject *self = (CodecObject *)codec;
    if (n < self->length) return short_frame(self, n);
    int exact = PyDict_CheckExact(values);
    for (Py_ssize_t i = 0; i < self->n; i++) {
        PyObject *v = value_of(&self->sig[i], data);
        if (v == NULL) return -1;
        int failed = exact ? PyDict_SetItem(values, self->sig[i].name, v)
                           : PyObject_SetItem(values, self->sig[i].name, v);
        Py_DECREF(v);
        if (failed) return -1;
    }
    return 0;
}

static PyObject *Codec_decode_into(CodecObject *self, PyObject *const *args, Py_ssize_t nargs) {
    if (nargs != 2) {
        PyErr_SetString(PyExc_TypeError, "decode_into(data, values)");
        return NULL;
    }
    Py_buffer b;
    if (data_bytes(args[0], &b) < 0) return NULL;
    int failed = codec_decode_into((PyObject *)self, b.buf, b.len, args[1]);
    PyBuffer_Release(&b);
    if (failed) return NULL;
    Py_RETURN_NONE;
}

static PyObject *Codec_decode(CodecObject *self, PyObject *data) {
    PyObject *values = PyDict_New();
    if (values == NULL) return NULL;
    Py_buffer b;
    if (data_bytes(data, &b) < 0) {
        Py_DECREF(values);
        return NULL;
    }
    int failed = codec_decode_into((PyObject *)self, b.buf, b.len, values);
    PyBuffer_Release(&b);
    if (failed) {
        Py_DECREF(values);
        return NULL;
    }
    return values;
}

static PyMethodDef Codec_methods[] = {
    {"encode", (PyCFunction)Codec_encode, METH_O, "the frame's data bytes for values"},
    {"decode", (PyCFunction)Codec_decode, METH_O, "the values of a frame's data bytes"},
    {"decode_into", (PyCFunction)(void (*)(void))Codec_decode_into, METH_FASTCALL,
     "decodes data into a table of values"},
    {NULL, NULL, 0, NULL},
};

PyTypeObject CodecType = {
    PyVarObject_HEAD_INIT(NULL, 0).tp_name = "cosim._kernel.Codec",
    .tp_basicsize = sizeof(CodecObject),
    .tp_dealloc = (destructor)Codec_dealloc,
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "Codec(message, length, signals, slow_encode): one message's codec",
    .tp_methods = Codec_methods,
    .tp_new = Codec_new,
};
