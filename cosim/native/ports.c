/* ports.c: a node runtime's receive fast path, its transmit loop, and the dispatch of one
 * tick's frames to every runtime of an in-process channel (cosim/runtime.py and
 * cosim/lockstep.py hold the Python reference of each).
 *
 * A Port is the receive side of one NodeRuntime: the standard IDs it takes and the decoder
 * of each, the tables of its Inputs (latest values, the tick and the frame each message
 * last came in), and the runtime's general path (`slow`) for what the fast path does not
 * take: extended, remote and error frames and unknown IDs, or every frame of a runtime with
 * hooks or an on_frame that decodes (`general`). A runtime whose node watches the frames
 * undecoded (the bus monitor) has its on_frame called from here (`on_frame`) for each frame
 * the fast path took, as the general path would: a Watch (watch.c) without a Python call. */
#include "kernel.h"

#include <stddef.h>
#include <stdlib.h>

typedef struct {
    PyObject_HEAD
    PyObject *subscribed; /* dict: standard ID -> (message name, decoder or None) */
    PyObject *values, *last_tick, *last_frame;
    PyObject *inputs;  /* the runtime's Inputs: its tick is set at each dispatch */
    PyObject *slow;    /* slow(tick, frames): the general path */
    PyObject *problem; /* problem(frame, detail): a malformed frame, counted */
    PyObject *bus;     /* the bus the runtime sends on: its own frames are not its input */
    PyObject *pending; /* a general port's frames of one dispatch */
    PyObject *on_frame; /* on_frame(tick, frame, None) of each frame taken, or None */
    int general;
    Py_ssize_t received; /* frames dispatch gave it */
} PortObject;

static PyObject *tick_name;

static int Port_traverse(PortObject *self, visitproc visit, void *arg) {
    Py_VISIT(self->subscribed);
    Py_VISIT(self->values);
    Py_VISIT(self->last_tick);
    Py_VISIT(self->last_frame);
    Py_VISIT(self->inputs);
    Py_VISIT(self->slow);
    Py_VISIT(self->problem);
    Py_VISIT(self->bus);
    Py_VISIT(self->pending);
    Py_VISIT(self->on_frame);
    return 0;
}

static int Port_clear(PortObject *self) {
    Py_CLEAR(self->subscribed);
    Py_CLEAR(self->values);
    Py_CLEAR(self->last_tick);
    Py_CLEAR(self->last_frame);
    Py_CLEAR(self->inputs);
    Py_CLEAR(self->slow);
    Py_CLEAR(self->problem);
    Py_CLEAR(self->bus);
    Py_CLEAR(self->pending);
    Py_CLEAR(self->on_frame);
    return 0;
}

static void Port_dealloc(PortObject *self) {
    PyObject_GC_UnTrack(self);
    Port_clear(self);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

static PyObject *Port_new(PyTypeObject *type, PyObject *args, PyObject *kw) {
    PyObject *subscribed, *values, *last_tick, *last_frame, *inputs, *slow, *problem;
    PyObject *on_frame = Py_None;
    int general;
    if (!PyArg_ParseTuple(args, "O!O!O!O!OOOp|O", &PyDict_Type, &subscribed, &PyDict_Type,
                          &values, &PyDict_Type, &last_tick, &PyDict_Type, &last_frame,
                          &inputs, &slow, &problem, &general, &on_frame))
        return NULL;
    PortObject *self = (PortObject *)type->tp_alloc(type, 0);
    if (self == NULL) return NULL;
    self->subscribed = Py_NewRef(subscribed);
    self->values = Py_NewRef(values);
    self->last_tick = Py_NewRef(last_tick);
    self->last_frame = Py_NewRef(last_frame);
    self->inputs = Py_NewRef(inputs);
    self->slow = Py_NewRef(slow);
    self->problem = Py_NewRef(problem);
    self->bus = Py_NewRef(Py_None);
    self->general = general;
    self->on_frame = Py_NewRef(on_frame);
    self->pending = PyList_New(0);
    if (self->pending == NULL) {
        Py_DECREF(self);
        return NULL;
    }
    return (PyObject *)self;
}

/* A malformed frame: the decoder's ValueError becomes the runtime's count of it. */
static int malformed(PortObject *p, PyObject *frame) {
    PyObject *type, *value, *tb;
    PyErr_Fetch(&type, &value, &tb);
    PyErr_NormalizeException(&type, &value, &tb);
    PyObject *text = value ? PyObject_Str(value) : PyUnicode_FromString("");
    Py_XDECREF(type);
    Py_XDECREF(value);
    Py_XDECREF(tb);
    if (text == NULL) return -1;
    PyObject *r = PyObject_CallFunctionObjArgs(p->problem, frame, text, NULL);
    Py_DECREF(text);
    Py_XDECREF(r);
    return r == NULL ? -1 : 0;
}

/* A standard data frame of a subscribed message: decoded into the values (a short one is
 * counted, and changes nothing), its tick and frame noted. 0 done, -1 error. */
static int take_entry(PortObject *p, PyObject *tick, PyObject *frame, FrameView *v,
                      PyObject *entry) {
    PyObject *name = PyTuple_GET_ITEM(entry, 0), *decoder = PyTuple_GET_ITEM(entry, 1);
    if (decoder != Py_None) {
        int failed;
        if (Codec_Check(decoder)) {
            Py_buffer b;
            if (data_bytes(v->data, &b) < 0) return -1;
            failed = codec_decode_into(decoder, b.buf, b.len, p->values);
            PyBuffer_Release(&b);
        } else {
            PyObject *r = PyObject_CallFunctionObjArgs(decoder, v->data, p->values, NULL);
            failed = r == NULL;
            Py_XDECREF(r);
        }
        if (failed) return PyErr_ExceptionMatches(PyExc_ValueError) ? malformed(p, frame) : -1;
    }
    if (PyDict_SetItem(p->last_tick, name, tick) < 0) return -1;
    return PyDict_SetItem(p->last_frame, name, frame);
}

/* 1 taken by the fast path, 0 for the general path, -1 error. */
static int take(PortObject *p, PyObject *tick, PyObject *frame) {
    FrameView v;
    if (frame_view(frame, &v) < 0) return -1;
    int r = 0;
    if (!(v.extended || v.remote || v.error)) {
        PyObject *entry = PyDict_GetItemWithError(p->subscribed, v.arbitration_id);
        if (entry != NULL && PyTuple_CheckExact(entry) && PyTuple_GET_SIZE(entry) == 2)
            r = take_entry(p, tick, frame, &v, entry) < 0 ? -1 : 1;
        else if (PyErr_Occurred())
            r = -1;
    }
    if (r == 1 && p->on_frame != Py_None && Watch_Check(p->on_frame)) {
        /* no Python call, and no tick to set: a watch reads no input */
        if (watch_take(p->on_frame, tick, &v) < 0) r = -1;
        frame_release(&v);
        return r;
    }
    frame_release(&v);
    if (r == 1 && p->on_frame != Py_None) { /* as the general path: the tick, then on_frame */
        if (PyObject_SetAttr(p->inputs, tick_name, tick) < 0) return -1;
        PyObject *done = PyObject_CallFunctionObjArgs(p->on_frame, tick, frame, Py_None, NULL);
        if (done == NULL) return -1;
        Py_DECREF(done);
    }
    return r;
}

static int general_one(PortObject *p, PyObject *tick, PyObject *frame) {
    PyObject *one = PyTuple_Pack(1, frame);
    if (one == NULL) return -1;
    PyObject *r = PyObject_CallFunctionObjArgs(p->slow, tick, one, NULL);
    Py_DECREF(one);
    Py_XDECREF(r);
    return r == NULL ? -1 : 0;
}

static int deliver_one(PortObject *p, PyObject *tick, PyObject *frame) {
    int r = take(p, tick, frame);
    if (r < 0) return -1;
    return r ? 0 : general_one(p, tick, frame);
}

/* deliver(tick, frames): frames in canonical order, as NodeRuntime.deliver's fast path */
static PyObject *Port_deliver(PortObject *self, PyObject *const *args, Py_ssize_t nargs) {
    if (nargs != 2) {
        PyErr_SetString(PyExc_TypeError, "deliver(tick, frames)");
        return NULL;
    }
    PyObject *seq = PySequence_Fast(args[1], "frames must be a sequence");
    if (seq == NULL) return NULL;
    Py_ssize_t n = PySequence_Fast_GET_SIZE(seq);
    for (Py_ssize_t i = 0; i < n; i++) {
        if (deliver_one(self, args[0], PySequence_Fast_GET_ITEM(seq, i)) < 0) {
            Py_DECREF(seq);
            return NULL;
        }
    }
    Py_DECREF(seq);
    Py_RETURN_NONE;
}

static PyObject *Port_get_received(PortObject *self, void *closure) {
    return PyLong_FromSsize_t(self->received);
}

static PyObject *Port_get_bus(PortObject *self, void *closure) { return Py_NewRef(self->bus); }

static int Port_set_bus(PortObject *self, PyObject *value, void *closure) {
    if (value == NULL) value = Py_None;
    Py_SETREF(self->bus, Py_NewRef(value));
    return 0;
}

static PyMethodDef Port_methods[] = {
    {"deliver", (PyCFunction)(void (*)(void))Port_deliver, METH_FASTCALL,
     "takes in a tick's frames, in canonical order"},
    {NULL, NULL, 0, NULL},
};

static PyGetSetDef Port_getset[] = {
    {"received", (getter)Port_get_received, NULL, "frames dispatch gave the port", NULL},
    {"bus", (getter)Port_get_bus, (setter)Port_set_bus, "the bus the runtime sends on", NULL},
    {NULL, NULL, NULL, NULL, NULL},
};

PyTypeObject PortType = {
    PyVarObject_HEAD_INIT(NULL, 0).tp_name = "cosim._kernel.Port",
    .tp_basicsize = sizeof(PortObject),
    .tp_dealloc = (destructor)Port_dealloc,
    .tp_traverse = (traverseproc)Port_traverse,
    .tp_clear = (inquiry)Port_clear,
    .tp_flags = Py_TPFLAGS_DEFAULT | Py_TPFLAGS_HAVE_GC,
    .tp_doc = "Port(subscribed, values, last_tick, last_frame, inputs, slow, problem, "
              "general[, on_frame]): the receive side of a node runtime",
    .tp_methods = Port_methods,
    .tp_getset = Port_getset,
    .tp_new = Port_new,
};

/* -- dispatch: one tick's frames of an in-process channel to all its runtimes ---------- */

typedef struct {
    long long id;
    Py_ssize_t index;
} Order;

static int by_id(const void *a, const void *b) {
    const Order *x = a, *y = b;
    if (x->id != y->id) return x->id < y->id ? -1 : 1;
    return x->index < y->index ? -1 : (x->index > y->index);
}

static int to_port(PortObject *p, PyObject *tick, PyObject *frame) {
    p->received++;
    if (p->general) return PyList_Append(p->pending, frame);
    return deliver_one(p, tick, frame);
}

/* The ports a frame goes to: the channel's route of its ID (standard IDs are looked up
 * here, the rest asked of route_of, which also fills the table). New reference. */
static PyObject *route(PyObject *routes, PyObject *route_of, PyObject *frame, FrameView *v) {
    if (!v->extended) {
        PyObject *found = PyDict_GetItemWithError(routes, v->arbitration_id);
        if (found != NULL) return Py_NewRef(found);
        if (PyErr_Occurred()) return NULL;
    }
    return PyObject_CallOneArg(route_of, frame);
}

static int dispatch_one(PyObject *entry, PyObject *routes, PyObject *route_of, PyObject *tick) {
    PyObject *frame = PyTuple_GET_ITEM(entry, 0), *sender = PyTuple_GET_ITEM(entry, 1);
    FrameView v;
    if (frame_view(frame, &v) < 0) return -1;
    PyObject *ports = route(routes, route_of, frame, &v);
    frame_release(&v);
    if (ports == NULL) return -1;
    PyObject *seq = PySequence_Fast(ports, "a route is a sequence of ports");
    Py_DECREF(ports);
    if (seq == NULL) return -1;
    int failed = 0;
    for (Py_ssize_t j = 0; j < PySequence_Fast_GET_SIZE(seq) && !failed; j++) {
        PortObject *p = (PortObject *)PySequence_Fast_GET_ITEM(seq, j);
        if (!Py_IS_TYPE(p, &PortType)) {
            PyErr_SetString(PyExc_TypeError, "a route holds ports");
            failed = 1;
        } else if (p->bus != sender) {
            failed = to_port(p, tick, frame) < 0;
        }
    }
    Py_DECREF(seq);
    return failed ? -1 : 0;
}

static int sorted_log(PyObject *log, Py_ssize_t n, Order *order) {
    for (Py_ssize_t i = 0; i < n; i++) {
        PyObject *entry = PyList_GET_ITEM(log, i);
        if (!PyTuple_CheckExact(entry) || PyTuple_GET_SIZE(entry) != 2) {
            PyErr_SetString(PyExc_TypeError, "the channel's log holds (frame, sender) pairs");
            return -1;
        }
        FrameView v;
        if (frame_view(PyTuple_GET_ITEM(entry, 0), &v) < 0) return -1;
        order[i].id = PyLong_AsLongLong(v.arbitration_id);
        order[i].index = i;
        frame_release(&v);
        if (order[i].id == -1 && PyErr_Occurred()) return -1;
    }
    qsort(order, n, sizeof(Order), by_id); /* stable: the index breaks ties */
    return 0;
}

static int general_ports(PyObject *ports, PyObject *tick) {
    for (Py_ssize_t i = 0; i < PyList_GET_SIZE(ports); i++) {
        PortObject *p = (PortObject *)PyList_GET_ITEM(ports, i);
        if (PyObject_SetAttr(p->inputs, tick_name, tick) < 0) return -1;
        if (!p->general || PyList_GET_SIZE(p->pending) == 0) continue;
        PyObject *frames = p->pending;
        p->pending = PyList_New(0);
        if (p->pending == NULL) {
            p->pending = frames;
            return -1;
        }
        PyObject *r = PyObject_CallFunctionObjArgs(p->slow, tick, frames, NULL);
        Py_DECREF(frames);
        if (r == NULL) return -1;
        Py_DECREF(r);
    }
    return 0;
}

/* dispatch(ports, routes, route_of, tick, log): the frames of the log, (frame, sender bus)
 * in the order they were sent, to every port whose route takes them but the sender's, in
 * canonical order (by ID, stable); the general ports' frames then go through their general
 * path, port by port. The log's frames are removed from it. */
PyObject *ports_dispatch(PyObject *module, PyObject *const *args, Py_ssize_t nargs) {
    if (nargs != 5 || !PyList_CheckExact(args[0]) || !PyDict_CheckExact(args[1]) ||
        !PyList_CheckExact(args[4])) {
        PyErr_SetString(PyExc_TypeError,
                        "dispatch(ports: list, routes: dict, route_of, tick, log: list)");
        return NULL;
    }
    PyObject *ports = args[0], *routes = args[1], *route_of = args[2], *tick = args[3];
    PyObject *log = args[4];
    for (Py_ssize_t i = 0; i < PyList_GET_SIZE(ports); i++) {
        if (!Py_IS_TYPE(PyList_GET_ITEM(ports, i), &PortType)) {
            PyErr_SetString(PyExc_TypeError, "dispatch: ports must be Port objects");
            return NULL;
        }
    }
    Py_ssize_t n = PyList_GET_SIZE(log);
    PyObject *taken = PyList_GetSlice(log, 0, n); /* a sender may add to the log meanwhile */
    if (taken == NULL || PyList_SetSlice(log, 0, n, NULL) < 0) {
        Py_XDECREF(taken);
        return NULL;
    }
    Order *order = PyMem_Malloc((n ? n : 1) * sizeof(Order));
    int failed = order == NULL || sorted_log(taken, n, order) < 0;
    for (Py_ssize_t i = 0; i < n && !failed; i++)
        failed = dispatch_one(PyList_GET_ITEM(taken, order[i].index), routes, route_of, tick) < 0;
    PyMem_Free(order);
    Py_DECREF(taken);
    if (failed) return order == NULL && !PyErr_Occurred() ? PyErr_NoMemory() : NULL;
    if (general_ports(ports, tick) < 0) return NULL;
    Py_RETURN_NONE;
}

/* -- the transmit loop --------------------------------------------------------------- */

static PyObject *values_of(PyObject *out, PyObject *name) {
    if (PyDict_CheckExact(out)) {
        PyObject *v = PyDict_GetItemWithError(out, name);
        return v == NULL ? NULL : Py_NewRef(v);
    }
    PyObject *v = PyObject_CallMethod(out, "get", "O", name);
    if (v == Py_None) Py_CLEAR(v);
    return v;
}

static int count_alive(PyObject *values, PyObject *alive, PyObject *counter) {
    PyObject *c = PyDict_GetItemWithError(alive, counter);
    if (c == NULL) {
        if (!PyErr_Occurred()) PyErr_SetObject(PyExc_KeyError, counter);
        return -1;
    }
    Py_INCREF(c);
    long now = PyLong_AsLong(c);
    int failed = (now == -1 && PyErr_Occurred()) || PyObject_SetItem(values, counter, c) < 0;
    Py_DECREF(c);
    if (failed) return -1;
    PyObject *next = PyLong_FromLong((now + 1) & 0xFF);
    if (next == NULL) return -1;
    failed = PyDict_SetItem(alive, counter, next);
    Py_DECREF(next);
    return failed;
}

static PyObject *encoded_frame(PyObject *t, PyObject *id, PyObject *ext, PyObject *encoder,
                               PyObject *values) {
    if (Codec_Check(encoder)) {
        unsigned char buf[64];
        int ok = codec_pack(encoder, values, buf);
        if (ok < 0) return NULL;
        if (ok) return frame_new(t, id, ext, buf, codec_length(encoder));
        encoder = codec_slow_encoder(encoder);
    }
    PyObject *data = PyObject_CallOneArg(encoder, values);
    if (data == NULL) return NULL;
    Py_buffer b;
    PyObject *frame = NULL;
    if (data_bytes(data, &b) == 0) {
        frame = frame_new(t, id, ext, b.buf, b.len);
        PyBuffer_Release(&b);
    }
    Py_DECREF(data);
    return frame;
}

static int put_out(PyObject *frame, PyObject *sink, PyObject *log, PyObject *sender) {
    if (log == Py_None) {
        PyObject *r = PyObject_CallOneArg(sink, frame);
        Py_XDECREF(r);
        return r == NULL ? -1 : 0;
    }
    if (sender == Py_None) return PyList_Append(log, frame);
    PyObject *entry = PyTuple_Pack(2, frame, sender);
    if (entry == NULL) return -1;
    int failed = PyList_Append(log, entry);
    Py_DECREF(entry);
    return failed;
}

static int send_entry(PyObject *entry, long long tick, PyObject *t, PyObject *out,
                      PyObject *alive, PyObject *sink, PyObject *log, PyObject *sender) {
    if (!PyTuple_CheckExact(entry) || PyTuple_GET_SIZE(entry) != 6) {
        PyErr_SetString(PyExc_TypeError, "a plan entry is a 6-tuple");
        return -1;
    }
    long long period = PyLong_AsLongLong(PyTuple_GET_ITEM(entry, 0));
    if (period == -1 && PyErr_Occurred()) return -1;
    if (period <= 0 || tick % period) return 0;
    PyObject *values = values_of(out, PyTuple_GET_ITEM(entry, 1));
    if (values == NULL) return PyErr_Occurred() ? -1 : 0;
    PyObject *counter = PyTuple_GET_ITEM(entry, 5);
    PyObject *frame = NULL;
    if (counter == Py_None || count_alive(values, alive, counter) == 0)
        frame = encoded_frame(t, PyTuple_GET_ITEM(entry, 2), PyTuple_GET_ITEM(entry, 3),
                              PyTuple_GET_ITEM(entry, 4), values);
    Py_DECREF(values);
    if (frame == NULL) return -1;
    int failed = put_out(frame, sink, log, sender);
    Py_DECREF(frame);
    return failed ? -1 : 1;
}

/* send_due(plan, tick, t, out, alive, sink, log, sender) -> frames sent: the messages of the
 * plan, (period, name, frame ID, extended, encoder, alive counter or None), due this tick
 * and in the node's output, each with its alive counter, encoded and framed at t; to
 * sink(frame), or appended to log ((frame, sender) pairs, or frames if sender is None). */
PyObject *ports_send_due(PyObject *module, PyObject *const *args, Py_ssize_t nargs) {
    if (nargs != 8 || !PyTuple_CheckExact(args[0]) || !PyDict_CheckExact(args[4]) ||
        !(args[6] == Py_None || PyList_CheckExact(args[6]))) {
        PyErr_SetString(PyExc_TypeError,
                        "send_due(plan: tuple, tick, t, out, alive: dict, sink, log, sender)");
        return NULL;
    }
    long long tick = PyLong_AsLongLong(args[1]);
    if (tick == -1 && PyErr_Occurred()) return NULL;
    Py_ssize_t sent = 0;
    for (Py_ssize_t i = 0; i < PyTuple_GET_SIZE(args[0]); i++) {
        int r = send_entry(PyTuple_GET_ITEM(args[0], i), tick, args[2], args[3], args[4],
                           args[5], args[6], args[7]);
        if (r < 0) return NULL;
        sent += r;
    }
    return PyLong_FromSsize_t(sent);
}

int ports_init(void) {
    tick_name = PyUnicode_InternFromString("tick");
    return tick_name == NULL ? -1 : 0;
}

/* -- a runtime's transmit phase (its hooks in Python: before, and the sink) ------------ */

typedef struct {
    PyObject_HEAD
    vectorcallfunc vectorcall;
    PyObject *step;   /* the node's step(t, inputs) */
    PyObject *inputs; /* its Inputs */
    double dt;
    PyObject *plan, *alive; /* as send_due takes them */
    PyObject *sink, *log, *tag;
    PyObject *outbox; /* the runtime's list of extra frames: flush() sends them */
    PyObject *flush;
    PyObject *before; /* the hooks' on_tick(tick, t) before the step, or None */
    PyObject *hooked; /* a bool a plan entry: its frames to the sink even with a log; or None */
    Py_ssize_t sent;
} SenderObject;

static int Sender_traverse(SenderObject *self, visitproc visit, void *arg) {
    Py_VISIT(self->step);
    Py_VISIT(self->inputs);
    Py_VISIT(self->plan);
    Py_VISIT(self->alive);
    Py_VISIT(self->sink);
    Py_VISIT(self->log);
    Py_VISIT(self->tag);
    Py_VISIT(self->outbox);
    Py_VISIT(self->flush);
    Py_VISIT(self->before);
    Py_VISIT(self->hooked);
    return 0;
}

static int Sender_clear(SenderObject *self) {
    Py_CLEAR(self->step);
    Py_CLEAR(self->inputs);
    Py_CLEAR(self->plan);
    Py_CLEAR(self->alive);
    Py_CLEAR(self->sink);
    Py_CLEAR(self->log);
    Py_CLEAR(self->tag);
    Py_CLEAR(self->outbox);
    Py_CLEAR(self->flush);
    Py_CLEAR(self->before);
    Py_CLEAR(self->hooked);
    return 0;
}

static void Sender_dealloc(SenderObject *self) {
    PyObject_GC_UnTrack(self);
    Sender_clear(self);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

static PyObject *Sender_vectorcall(PyObject *self, PyObject *const *args, size_t nargsf,
                                   PyObject *kwnames);

/* Sender(step, inputs, dt, plan, alive, sink, outbox, flush[, before[, hooked]]) */
static PyObject *Sender_new(PyTypeObject *type, PyObject *args, PyObject *kw) {
    PyObject *step, *inputs, *plan, *alive, *sink, *outbox, *flush, *before = Py_None;
    PyObject *hooked = Py_None;
    double dt;
    if (!PyArg_ParseTuple(args, "OOdO!O!OO!O|OO", &step, &inputs, &dt, &PyTuple_Type, &plan,
                          &PyDict_Type, &alive, &sink, &PyList_Type, &outbox, &flush, &before,
                          &hooked))
        return NULL;
    if (hooked != Py_None &&
        (!PyTuple_CheckExact(hooked) || PyTuple_GET_SIZE(hooked) != PyTuple_GET_SIZE(plan))) {
        PyErr_SetString(PyExc_TypeError, "Sender: hooked is None or a tuple as long as plan");
        return NULL;
    }
    SenderObject *self = (SenderObject *)type->tp_alloc(type, 0);
    if (self == NULL) return NULL;
    self->step = Py_NewRef(step);
    self->inputs = Py_NewRef(inputs);
    self->dt = dt;
    self->plan = Py_NewRef(plan);
    self->alive = Py_NewRef(alive);
    self->sink = Py_NewRef(sink);
    self->outbox = Py_NewRef(outbox);
    self->flush = Py_NewRef(flush);
    self->before = Py_NewRef(before);
    self->hooked = Py_NewRef(hooked);
    self->log = Py_NewRef(Py_None);
    self->tag = Py_NewRef(Py_None);
    self->vectorcall = Sender_vectorcall;
    return (PyObject *)self;
}

/* sender(tick) -> frames made: t = tick dt, before(tick, t) if there is one, the node's
 * step(t, inputs), then its due messages as send_due sends them; those of a plan entry
 * flagged in hooked go to the sink (the hooks) even where the others go to the log. */
static PyObject *Sender_vectorcall(PyObject *callable, PyObject *const *args, size_t nargsf,
                                   PyObject *kwnames) {
    SenderObject *self = (SenderObject *)callable;
    if (PyVectorcall_NARGS(nargsf) != 1 || kwnames != NULL) {
        PyErr_SetString(PyExc_TypeError, "sender(tick)");
        return NULL;
    }
    long long tick = PyLong_AsLongLong(args[0]);
    if (tick == -1 && PyErr_Occurred()) return NULL;
    PyObject *t = PyFloat_FromDouble((double)tick * self->dt);
    if (t == NULL) return NULL;
    if (self->before != Py_None) {
        PyObject *r = PyObject_CallFunctionObjArgs(self->before, args[0], t, NULL);
        if (r == NULL) {
            Py_DECREF(t);
            return NULL;
        }
        Py_DECREF(r);
    }
    PyObject *out = PyObject_CallFunctionObjArgs(self->step, t, self->inputs, NULL);
    Py_ssize_t sent = 0;
    int failed = out == NULL;
    for (Py_ssize_t i = 0; i < PyTuple_GET_SIZE(self->plan) && !failed; i++) {
        PyObject *log = self->log;
        if (self->hooked != Py_None && PyTuple_GET_ITEM(self->hooked, i) == Py_True)
            log = Py_None;
        int r = send_entry(PyTuple_GET_ITEM(self->plan, i), tick, t, out, self->alive,
                           self->sink, log, self->tag);
        failed = r < 0;
        sent += r > 0;
    }
    Py_DECREF(t);
    Py_XDECREF(out);
    if (failed) return NULL;
    self->sent += sent;
    if (PyList_GET_SIZE(self->outbox)) { /* extra frames: the runtime sends and counts them */
        PyObject *extra = PyObject_CallNoArgs(self->flush);
        if (extra == NULL) return NULL;
        Py_ssize_t n = PyLong_AsSsize_t(extra);
        Py_DECREF(extra);
        if (n == -1 && PyErr_Occurred()) return NULL;
        sent += n;
    }
    return PyLong_FromSsize_t(sent);
}

static PyObject *Sender_get_sent(SenderObject *self, void *closure) {
    return PyLong_FromSsize_t(self->sent);
}

/* sink(log, tag): frames to log ((frame, tag) pairs, or frames with tag None) from now on;
 * sink(None, None): to the sink callable again */
static PyObject *Sender_sink(SenderObject *self, PyObject *const *args, Py_ssize_t nargs) {
    if (nargs != 2 || !(args[0] == Py_None || PyList_CheckExact(args[0]))) {
        PyErr_SetString(PyExc_TypeError, "sink(log: list or None, tag)");
        return NULL;
    }
    Py_SETREF(self->log, Py_NewRef(args[0]));
    Py_SETREF(self->tag, Py_NewRef(args[1]));
    Py_RETURN_NONE;
}

static PyMethodDef Sender_methods[] = {
    {"sink", (PyCFunction)(void (*)(void))Sender_sink, METH_FASTCALL,
     "sink(log, tag): where the frames go"},
    {NULL, NULL, 0, NULL},
};

static PyGetSetDef Sender_getset[] = {
    {"sent", (getter)Sender_get_sent, NULL, "frames sent so far", NULL},
    {NULL, NULL, NULL, NULL, NULL},
};

PyTypeObject SenderType = {
    PyVarObject_HEAD_INIT(NULL, 0).tp_name = "cosim._kernel.Sender",
    .tp_basicsize = sizeof(SenderObject),
    .tp_dealloc = (destructor)Sender_dealloc,
    .tp_traverse = (traverseproc)Sender_traverse,
    .tp_clear = (inquiry)Sender_clear,
    .tp_call = PyVectorcall_Call,
    .tp_vectorcall_offset = offsetof(SenderObject, vectorcall),
    .tp_flags = Py_TPFLAGS_DEFAULT | Py_TPFLAGS_HAVE_GC | Py_TPFLAGS_HAVE_VECTORCALL,
    .tp_doc = "Sender(step, inputs, dt, plan, alive, sink, outbox, flush[, before[, hooked]]): "
              "a runtime's transmit phase",
    .tp_methods = Sender_methods,
    .tp_getset = Sender_getset,
    .tp_new = Sender_new,
};
