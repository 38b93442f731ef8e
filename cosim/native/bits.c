/* bits.c: a classical CAN frame's length on the wire, stuff bits included, from its
 * arbitration key, data and DLC: cosim.framebits.keyed_bits, with its tables.
 *
 * framebits.py builds the tables and the cache of each header (SOF .. DLC) worked out bit
 * by bit; tables() hands here its 8-bit steps (CRC-15 8 bits at a time, stuffing of 8 bits
 * from each stuffing state) and the 7-bit stuffing step. The Python loop takes 16 bits a
 * step through tables composed of those; this one takes the same steps a byte at a time,
 * with tables small enough to stay in the processor's cache. */
#include "kernel.h"

#include "bits.h"
#include "map.h"

static Py_buffer crc8, stuff8, stuff7;
static PyObject *headers; /* dict: (key << 4) | dlc -> (crc, state, bits) */
static PyObject *header;  /* header(key, dlc) -> the same, filling the dict */
static Map known;         /* the headers met so far, looked up without Python objects */
static int ready;

static int table(PyObject *obj, Py_buffer *view, Py_ssize_t items, Py_ssize_t itemsize) {
    if (PyObject_GetBuffer(obj, view, PyBUF_SIMPLE) < 0) return -1;
    if (view->len != items * itemsize) {
        PyBuffer_Release(view);
        PyErr_SetString(PyExc_ValueError, "a frame-bits table of the wrong size");
        return -1;
    }
    return 0;
}

/* tables(crc8: array('H', 256), stuff8: bytes (8 x 256), stuff7: bytes (8 x 128),
 * headers: dict, header: callable) */
int bits_tables(PyObject *module, PyObject *args) {
    PyObject *c8, *s8, *s7, *h, *fn;
    if (!PyArg_ParseTuple(args, "OOOO!O", &c8, &s8, &s7, &PyDict_Type, &h, &fn)) return -1;
    if (ready) return 0;
    if (table(c8, &crc8, 256, 2) < 0) return -1;
    if (table(s8, &stuff8, 8 << 8, 1) < 0) return -1;
    if (table(s7, &stuff7, 8 << 7, 1) < 0) return -1;
    headers = Py_NewRef(h);
    header = Py_NewRef(fn);
    ready = 1;
    return 0;
}

/* A header's entry from framebits' cache, worked out there if it is not yet. */
static int header_from_python(unsigned long long key, int dlc, int64_t v[3]) {
    PyObject *index = PyLong_FromUnsignedLongLong((key << 4) | (unsigned)dlc);
    if (index == NULL) return -1;
    PyObject *entry = PyDict_GetItemWithError(headers, index);
    Py_XINCREF(entry);
    Py_DECREF(index);
    if (entry == NULL) {
        if (PyErr_Occurred()) return -1;
        entry = PyObject_CallFunction(header, "Ki", key, dlc);
        if (entry == NULL) return -1;
    }
    long crc, state, bits;
    int ok = PyArg_ParseTuple(entry, "lll", &crc, &state, &bits);
    Py_DECREF(entry);
    if (!ok) return -1;
    v[0] = crc;
    v[1] = state;
    v[2] = bits;
    return map_put(&known, key, (uint64_t)dlc, v);
}

static int header_of(unsigned long long key, int dlc, long *crc, long *state, long *bits) {
    int64_t found[3], *v = map_get(&known, key, (uint64_t)dlc);
    if (v == NULL) {
        if (header_from_python(key, dlc, found) < 0) return -1;
        v = found;
    }
    *crc = (long)v[0];
    *state = (long)v[1];
    *bits = (long)v[2];
    return 0;
}

long bits_of(unsigned long long key, const unsigned char *data, Py_ssize_t n, int dlc) {
    long crc, state, bits;
    if (!ready) {
        PyErr_SetString(PyExc_RuntimeError, "frame-bits tables not given");
        return -1;
    }
    if (header_of(key, dlc, &crc, &state, &bits) < 0) return -1;
    const unsigned short *c8 = crc8.buf;
    const unsigned char *s8 = stuff8.buf, *s7 = stuff7.buf;
    bits += 8 * n;
    for (Py_ssize_t i = 0; i < n; i++) {
        long byte = data[i];
        crc = ((crc << 8) & 0x7FFF) ^ c8[(crc >> 7) ^ byte];
        long t = s8[(state << 8) | byte];
        bits += t >> 3;
        state = t & 7;
    }
    long t = s8[(state << 8) | (crc >> 7)]; /* the CRC's 15 bits: 8, then 7 */
    bits += t >> 3;
    state = t & 7;
    return bits + (s7[(state << 7) | (crc & 0x7F)] >> 3);
}

/* keyed_bits(key, data, dlc) */
PyObject *bits_keyed(PyObject *module, PyObject *const *args, Py_ssize_t nargs) {
    if (nargs != 3) {
        PyErr_SetString(PyExc_TypeError, "keyed_bits(key, data, dlc)");
        return NULL;
    }
    unsigned long long key = PyLong_AsUnsignedLongLong(args[0]);
    long dlc = PyLong_AsLong(args[2]);
    if (PyErr_Occurred()) return NULL;
    Py_buffer b;
    if (data_bytes(args[1], &b) < 0) return NULL;
    long bits = b.len > 8 ? -1 : bits_of(key, b.buf, b.len, (int)dlc);
    PyBuffer_Release(&b);
    if (bits < 0) {
        if (!PyErr_Occurred()) PyErr_SetString(PyExc_ValueError, "more than 8 data bytes");
        return NULL;
    }
    return PyLong_FromLong(bits);
}
