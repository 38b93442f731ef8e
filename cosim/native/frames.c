/* frames.c: CAN frames as cosim.frames.make_frame makes them (python-can Message objects of
 * the kernel's Frame class), and their fields read back.
 *
 * python-can's Message keeps its fields in __slots__; register() is given the Frame class
 * and Message, and finds the slot of every field by its member descriptor, as CPython's
 * own attribute access does. A frame is then made by setting those slots, with the values
 * Frame.make gives them. Objects of other classes are read through their attributes. */
#include "kernel.h"

#include <structmember.h>

enum {
    TIMESTAMP,
    ARBITRATION_ID,
    IS_EXTENDED_ID,
    IS_REMOTE_FRAME,
    IS_ERROR_FRAME,
    IS_FD,
    BITRATE_SWITCH,
    ERROR_STATE_INDICATOR,
    IS_RX,
    CHANNEL,
    DATA,
    DLC,
    FIELDS
};

static const char *field_names[FIELDS] = {
    "timestamp",      "arbitration_id", "is_extended_id",        "is_remote_frame",
    "is_error_frame", "is_fd",          "bitrate_switch",        "error_state_indicator",
    "is_rx",          "channel",        "data",                  "dlc",
};

static PyTypeObject *frame_type;   /* cosim.frames.Frame */
static PyTypeObject *message_type; /* can.Message */
static Py_ssize_t offsets[FIELDS];
static PyObject *names[FIELDS]; /* interned attribute names */

int frames_ready(void) { return frame_type != NULL; }

PyObject *frames_register(PyObject *module, PyObject *args) {
    PyTypeObject *frame, *message;
    if (!PyArg_ParseTuple(args, "O!O!", &PyType_Type, &frame, &PyType_Type, &message))
        return NULL;
    if (!PyType_IsSubtype(frame, message)) {
        PyErr_SetString(PyExc_TypeError, "the frame class must derive from Message");
        return NULL;
    }
    for (int i = 0; i < FIELDS; i++) {
        PyObject *name = PyUnicode_InternFromString(field_names[i]);
        if (name == NULL) return NULL;
        PyObject *descr = PyDict_GetItemWithError(message->tp_dict, name);
        if (descr == NULL || !Py_IS_TYPE(descr, &PyMemberDescr_Type)) {
            Py_DECREF(name);
            if (!PyErr_Occurred())
                PyErr_Format(PyExc_TypeError, "Message has no slot %s", field_names[i]);
            return NULL;
        }
        PyMemberDef *member = ((PyMemberDescrObject *)descr)->d_member;
        if (member->type != T_OBJECT_EX) {
            Py_DECREF(name);
            PyErr_Format(PyExc_TypeError, "slot %s is not an object slot", field_names[i]);
            return NULL;
        }
        offsets[i] = member->offset;
        Py_XSETREF(names[i], name);
    }
    Py_INCREF(frame);
    Py_XSETREF(frame_type, frame);
    Py_INCREF(message);
    Py_XSETREF(message_type, message);
    Py_RETURN_NONE;
}

#define SLOT(obj, i) (*(PyObject **)((char *)(obj) + offsets[i]))

PyObject *frame_new(PyObject *t, PyObject *arbitration_id, PyObject *extended,
                    const unsigned char *data, Py_ssize_t n) {
    PyObject *bytes = PyByteArray_FromStringAndSize((const char *)data, n);
    if (bytes == NULL) return NULL;
    PyObject *dlc = PyLong_FromSsize_t(n);
    if (dlc == NULL) {
        Py_DECREF(bytes);
        return NULL;
    }
    PyObject *f = frame_type->tp_alloc(frame_type, 0);
    if (f == NULL) {
        Py_DECREF(bytes);
        Py_DECREF(dlc);
        return NULL;
    }
    SLOT(f, TIMESTAMP) = Py_NewRef(t);
    SLOT(f, ARBITRATION_ID) = Py_NewRef(arbitration_id);
    SLOT(f, IS_EXTENDED_ID) = Py_NewRef(PyObject_IsTrue(extended) ? Py_True : Py_False);
    SLOT(f, IS_REMOTE_FRAME) = Py_NewRef(Py_False);
    SLOT(f, IS_ERROR_FRAME) = Py_NewRef(Py_False);
    SLOT(f, IS_FD) = Py_NewRef(Py_False);
    SLOT(f, BITRATE_SWITCH) = Py_NewRef(Py_False);
    SLOT(f, ERROR_STATE_INDICATOR) = Py_NewRef(Py_False);
    SLOT(f, IS_RX) = Py_NewRef(Py_True);
    SLOT(f, CHANNEL) = Py_NewRef(Py_None);
    SLOT(f, DATA) = bytes;
    SLOT(f, DLC) = dlc;
    return f;
}

/* make(t, arbitration_id, is_extended, data): what Frame.make returns */
PyObject *frames_make(PyObject *module, PyObject *const *args, Py_ssize_t nargs) {
    if (nargs != 4) {
        PyErr_SetString(PyExc_TypeError, "make(t, arbitration_id, is_extended, data)");
        return NULL;
    }
    if (frame_type == NULL) {
        PyErr_SetString(PyExc_RuntimeError, "no frame class registered");
        return NULL;
    }
    Py_buffer b;
    if (data_bytes(args[3], &b) < 0) return NULL;
    PyObject *f = frame_new(args[0], args[1], args[2], b.buf, b.len);
    PyBuffer_Release(&b);
    return f;
}

static int truth(PyObject *frame, int field, int *out) {
    PyObject *v = PyObject_GetAttr(frame, names[field]);
    if (v == NULL) return -1;
    *out = PyObject_IsTrue(v);
    Py_DECREF(v);
    return *out < 0 ? -1 : 0;
}

/* The fields of a frame. A Message's are read through its slots and borrowed from it; an
 * object of another kind is read through its attributes, and the view owns what it got
 * (frame_release gives it back). */
int frame_view(PyObject *frame, FrameView *view) {
    view->owned = 0;
    if (message_type != NULL && PyObject_TypeCheck(frame, message_type)) {
        PyObject *id = SLOT(frame, ARBITRATION_ID), *data = SLOT(frame, DATA);
        PyObject *ext = SLOT(frame, IS_EXTENDED_ID), *remote = SLOT(frame, IS_REMOTE_FRAME);
        PyObject *error = SLOT(frame, IS_ERROR_FRAME);
        if (id && data && ext && remote && error) {
            view->arbitration_id = id;
            view->data = data;
            view->extended = ext == Py_False ? 0 : (ext == Py_True ? 1 : PyObject_IsTrue(ext));
            view->remote =
                remote == Py_False ? 0 : (remote == Py_True ? 1 : PyObject_IsTrue(remote));
            view->error = error == Py_False ? 0 : (error == Py_True ? 1 : PyObject_IsTrue(error));
            return view->extended < 0 || view->remote < 0 || view->error < 0 ? -1 : 0;
        }
    }
    view->arbitration_id = PyObject_GetAttr(frame, names[ARBITRATION_ID]);
    if (view->arbitration_id == NULL) return -1;
    view->data = PyObject_GetAttr(frame, names[DATA]);
    view->owned = 1;
    if (view->data == NULL || truth(frame, IS_EXTENDED_ID, &view->extended) < 0 ||
        truth(frame, IS_REMOTE_FRAME, &view->remote) < 0 ||
        truth(frame, IS_ERROR_FRAME, &view->error) < 0) {
        frame_release(view);
        return -1;
    }
    return 0;
}

void frame_release(FrameView *view) {
    if (view->owned) {
        Py_CLEAR(view->arbitration_id);
        Py_CLEAR(view->data);
        view->owned = 0;
    }
}

static PyObject *field(PyObject *frame, int i) {
    if (message_type != NULL && PyObject_TypeCheck(frame, message_type) && SLOT(frame, i))
        return Py_NewRef(SLOT(frame, i));
    return PyObject_GetAttr(frame, names[i]);
}

int frame_fd(PyObject *frame) {
    PyObject *v = field(frame, IS_FD);
    if (v == NULL) return -1;
    int r = PyObject_IsTrue(v);
    Py_DECREF(v);
    return r;
}

long frame_dlc(PyObject *frame) {
    PyObject *v = field(frame, DLC);
    if (v == NULL) return -1;
    long r = PyLong_AsLong(v);
    Py_DECREF(v);
    return r;
}

int data_bytes(PyObject *data, Py_buffer *buffer) {
    return PyObject_GetBuffer(data, buffer, PyBUF_SIMPLE);
}
