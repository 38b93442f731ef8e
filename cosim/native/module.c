/* module.c: the extension module cosim._kernel, built by cosim/native.py from these sources
 * at first use and loaded by cosim/compiled.py. */
#include "kernel.h"

int ports_init(void);

static PyObject *tables(PyObject *module, PyObject *args) {
    if (bits_tables(module, args) < 0) return NULL;
    Py_RETURN_NONE;
}

static PyMethodDef methods[] = {
    {"register", frames_register, METH_VARARGS,
     "register(Frame, Message): the frame class the kernel makes, and python-can's Message"},
    {"make", (PyCFunction)(void (*)(void))frames_make, METH_FASTCALL,
     "make(t, arbitration_id, is_extended, data): a frame, as Frame.make"},
    {"send_due", (PyCFunction)(void (*)(void))ports_send_due, METH_FASTCALL,
     "send_due(plan, tick, t, out, alive, sink, log, sender): a runtime's due messages sent"},
    {"dispatch", (PyCFunction)(void (*)(void))ports_dispatch, METH_FASTCALL,
     "dispatch(ports, routes, route_of, tick, log): a tick's frames to every port"},
    {"keyed_bits", (PyCFunction)(void (*)(void))bits_keyed, METH_FASTCALL,
     "keyed_bits(key, data, dlc): a frame's bits on the wire"},
    {"tables", tables, METH_VARARGS, "tables(crc8, crc16, stuff8, stuff16, stuff15, headers, "
     "header): framebits' tables, for keyed_bits"},
    {"gather", (PyCFunction)(void (*)(void))ticks_gather, METH_FASTCALL,
     "gather(fd, timeout, run, tick, want, box): the TICKs of a tick off a lockstep socket"},
    {"tick_frames", (PyCFunction)(void (*)(void))ticks_frames, METH_FASTCALL,
     "tick_frames(payload, count, skip, wanted, t): a TICK's frames, in canonical order"},
    {"tick_records", ticks_records, METH_O, "tick_records(frames): a TICK's frame records"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_kernel", "The kernel's compiled helper (see cosim/native/).", -1,
    methods,
};

PyMODINIT_FUNC PyInit__kernel(void) {
    if (PyType_Ready(&CodecType) < 0 || PyType_Ready(&PortType) < 0 ||
        PyType_Ready(&WireType) < 0 || PyType_Ready(&SenderType) < 0 ||
        PyType_Ready(&WatchType) < 0 || ports_init() < 0)
        return NULL;
    PyObject *m = PyModule_Create(&module);
    if (m == NULL) return NULL;
    if (PyModule_AddObjectRef(m, "Codec", (PyObject *)&CodecType) < 0 ||
        PyModule_AddObjectRef(m, "Port", (PyObject *)&PortType) < 0 ||
        PyModule_AddObjectRef(m, "Wire", (PyObject *)&WireType) < 0 ||
        PyModule_AddObjectRef(m, "Sender", (PyObject *)&SenderType) < 0 ||
        PyModule_AddObjectRef(m, "Watch", (PyObject *)&WatchType) < 0) {
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
