/* wire.c: the timed bus of an in-process channel, as cosim/timedbus.py's Controller.send and
 * TimedBus.advance do it, bit for bit; TimedBus reads its state back for the run summary.
 *
 * What the runtimes sent in a tick, (frame, sender), in the order sent, goes into the
 * senders' transmit queues (one per sender and arbitration key, tx_buffers deep: a frame
 * sent to a full one is dropped and counted); then the bus is carried from the tick's start
 * to the next one: whenever it is idle, the frames at the heads of the queues arbitrate
 * (the lowest key wins; among equals, the first queued) and the winner holds the bus for
 * its bits; a frame is delivered once its EOF has passed, as a copy stamped with its EOF,
 * to the channel's log (error frames pass at once). Arithmetic in doubles, in the order the
 * Python code does it. */
#include "kernel.h"

#include <stdlib.h>
#include <string.h>

#include "bits.h"
#include "map.h"

#define IFS_BITS 3

typedef struct {
    unsigned long long key;
    long long frames, bits, delayed, dropped;
    double latency, latency_max;
} Row;

typedef struct {
    long long held;
    Py_ssize_t row;
    PyObject *bus; /* the sender's bus: owned */
} Queue;

typedef struct {
    unsigned long long key;
    unsigned long long seq; /* the order queued: breaks ties, as a stable sort keeps it */
    PyObject *frame;        /* owned */
    Py_ssize_t queue;
    long long tick;
} Entry;

typedef struct {
    PyObject_HEAD
    double bitrate, tick_bits;
    long long depth, window_ticks, tick, seq;
    Map rows_by_key;         /* key -> row index */
    Map queues_by;           /* (sender, key) -> queue index */
    PyObject *error_type;    /* can.CanOperationError */
    PyObject *remote_copy;   /* remote_copy(frame, t): a remote frame's stamped copy */
    Row *rows;
    Py_ssize_t n_rows, cap_rows;
    Queue *queues;
    Py_ssize_t n_queues, cap_queues;
    Entry *pending; /* waiting for the bus, in arbitration order */
    Py_ssize_t n_pending, cap_pending;
    int busy;        /* a frame on the wire whose EOF is in a later tick */
    Entry on_wire;
    double eof;
    long bits;
    double free_at, overhang;
    double *windows; /* bits the bus was busy in each window */
    Py_ssize_t n_windows, cap_windows;
} WireObject;

static int grow(void **items, Py_ssize_t *cap, Py_ssize_t need, size_t size) {
    if (need <= *cap) return 0;
    Py_ssize_t cap2 = *cap ? *cap * 2 : 64;
    while (cap2 < need) cap2 *= 2;
    void *p = PyMem_Realloc(*items, cap2 * size);
    if (p == NULL) {
        PyErr_NoMemory();
        return -1;
    }
    *items = p;
    *cap = cap2;
    return 0;
}

static void Wire_dealloc(WireObject *self) {
    for (Py_ssize_t i = 0; i < self->n_pending; i++) Py_XDECREF(self->pending[i].frame);
    if (self->busy) Py_XDECREF(self->on_wire.frame);
    for (Py_ssize_t i = 0; i < self->n_queues; i++) Py_XDECREF(self->queues[i].bus);
    PyMem_Free(self->pending);
    PyMem_Free(self->queues);
    PyMem_Free(self->rows);
    PyMem_Free(self->windows);
    map_free(&self->rows_by_key);
    map_free(&self->queues_by);
    Py_XDECREF(self->error_type);
    Py_XDECREF(self->remote_copy);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

/* Wire(bitrate, dt, tx_buffers, window_ticks, error_type, remote_copy) */
static PyObject *Wire_new(PyTypeObject *type, PyObject *args, PyObject *kw) {
    double bitrate, dt;
    long long depth, window_ticks;
    PyObject *error_type, *remote_copy;
    if (!PyArg_ParseTuple(args, "ddLLOO", &bitrate, &dt, &depth, &window_ticks, &error_type,
                          &remote_copy))
        return NULL;
    WireObject *self = (WireObject *)type->tp_alloc(type, 0);
    if (self == NULL) return NULL;
    self->bitrate = bitrate;
    self->tick_bits = dt * bitrate; /* as TimedBus: dt * bitrate */
    self->depth = depth;
    self->window_ticks = window_ticks;
    self->error_type = Py_NewRef(error_type);
    self->remote_copy = Py_NewRef(remote_copy);
    return (PyObject *)self;
}

static unsigned long long arbitration_key(unsigned long long id, int extended, int remote) {
    if (!extended) return (id << 21) | ((unsigned long long)remote << 20);
    return ((id >> 18) << 21) | (3ULL << 19) | ((id & 0x3FFFF) << 1) | (unsigned)remote;
}

static Py_ssize_t row_of(WireObject *self, unsigned long long key) {
    int64_t *found = map_get(&self->rows_by_key, key, 0);
    if (found != NULL) return (Py_ssize_t)found[0];
    if (grow((void **)&self->rows, &self->cap_rows, self->n_rows + 1, sizeof(Row))) return -1;
    int64_t v[3] = {self->n_rows, 0, 0};
    if (map_put(&self->rows_by_key, key, 0, v) < 0) return -1;
    Row *row = &self->rows[self->n_rows];
    memset(row, 0, sizeof(Row));
    row->key = key;
    return self->n_rows++;
}

static Py_ssize_t queue_of(WireObject *self, PyObject *sender, unsigned long long key) {
    int64_t *found = map_get(&self->queues_by, (uint64_t)(uintptr_t)sender, key);
    if (found != NULL) return (Py_ssize_t)found[0];
    Py_ssize_t row = row_of(self, key);
    if (row < 0) return -1;
    if (grow((void **)&self->queues, &self->cap_queues, self->n_queues + 1, sizeof(Queue)))
        return -1;
    int64_t v[3] = {self->n_queues, 0, 0};
    if (map_put(&self->queues_by, (uint64_t)(uintptr_t)sender, key, v) < 0) return -1;
    Queue *q = &self->queues[self->n_queues];
    q->held = 0;
    q->row = row;
    q->bus = Py_NewRef(sender);
    return self->n_queues++;
}

static int log_pair(PyObject *log, PyObject *frame, PyObject *sender) {
    PyObject *entry = PyTuple_Pack(2, frame, sender);
    if (entry == NULL) return -1;
    int failed = PyList_Append(log, entry);
    Py_DECREF(entry);
    return failed;
}

/* One frame sent: into its queue (at the end of pending, sorted in after the tick's
 * sends), or dropped at a full one; an error frame straight on. */
static int enqueue(WireObject *self, PyObject *frame, PyObject *sender, PyObject *log) {
    FrameView v;
    if (frame_view(frame, &v) < 0) return -1;
    int failed = -1;
    if (v.error) {
        failed = log_pair(log, frame, sender);
        goto done;
    }
    int is_fd = frame_fd(frame);
    Py_ssize_t len = PyObject_Length(v.data);
    if (is_fd < 0 || len < 0) goto done;
    unsigned long long id = PyLong_AsUnsignedLongLong(v.arbitration_id);
    if (PyErr_Occurred()) goto done;
    if (is_fd || len > 8) {
        PyErr_Format(self->error_type, "timed bus: frame 0x%llX is not a classical CAN frame", id);
        goto done;
    }
    unsigned long long key = arbitration_key(id, v.extended, v.remote);
    Py_ssize_t q = queue_of(self, sender, key);
    if (q < 0) goto done;
    Queue *queue = &self->queues[q];
    failed = 0;
    if (queue->held >= self->depth) {
        self->rows[queue->row].dropped += 1;
        goto done;
    }
    if (grow((void **)&self->pending, &self->cap_pending, self->n_pending + 1, sizeof(Entry))) {
        failed = -1;
        goto done;
    }
    queue->held += 1;
    Entry *e = &self->pending[self->n_pending++];
    e->key = key;
    e->seq = self->seq++;
    e->frame = Py_NewRef(frame);
    e->queue = q;
    e->tick = self->tick;
done:
    frame_release(&v);
    return failed;
}

static int by_key(const void *a, const void *b) {
    const Entry *x = a, *y = b;
    if (x->key != y->key) return x->key < y->key ? -1 : 1;
    return x->seq < y->seq ? -1 : (x->seq > y->seq);
}

/* The entries queued this tick (pending[old:]) merged into the arbitration order of the
 * ones before, as a stable sort by key of both does. */
static int merge_pending(WireObject *self, Py_ssize_t old) {
    Py_ssize_t n = self->n_pending, added = n - old;
    if (added == 0) return 0;
    qsort(self->pending + old, added, sizeof(Entry), by_key);
    if (old == 0 || by_key(&self->pending[old - 1], &self->pending[old]) <= 0) return 0;
    Entry *merged = PyMem_Malloc(n * sizeof(Entry));
    if (merged == NULL) {
        PyErr_NoMemory();
        return -1;
    }
    Py_ssize_t i = 0, j = old, k = 0;
    while (i < old && j < n)
        merged[k++] = by_key(&self->pending[i], &self->pending[j]) <= 0 ? self->pending[i++]
                                                                          : self->pending[j++];
    while (i < old) merged[k++] = self->pending[i++];
    while (j < n) merged[k++] = self->pending[j++];
    memcpy(self->pending, merged, n * sizeof(Entry));
    PyMem_Free(merged);
    return 0;
}

/* The frame on the wire delivered: its queue freed, its row counted, its copy logged. */
static int deliver(WireObject *self, Entry *e, double eof, long bits, long long tick,
                   PyObject *log) {
    Queue *queue = &self->queues[e->queue];
    queue->held -= 1;
    Row *row = &self->rows[queue->row];
    row->frames += 1;
    row->bits += bits;
    double latency = eof - (double)e->tick * self->tick_bits;
    row->latency += latency;
    if (latency > row->latency_max) row->latency_max = latency;
    if (e->tick != tick) row->delayed += 1;
    PyObject *t = PyFloat_FromDouble(eof / self->bitrate);
    if (t == NULL) return -1;
    PyObject *copy = NULL;
    FrameView v;
    if (frame_view(e->frame, &v) == 0) {
        if (v.remote) {
            copy = PyObject_CallFunctionObjArgs(self->remote_copy, e->frame, t, NULL);
        } else {
            Py_buffer b;
            if (data_bytes(v.data, &b) == 0) {
                copy = frame_new(t, v.arbitration_id, v.extended ? Py_True : Py_False, b.buf,
                                 b.len);
                PyBuffer_Release(&b);
            }
        }
        frame_release(&v);
    }
    Py_DECREF(t);
    if (copy == NULL) return -1;
    int failed = log_pair(log, copy, queue->bus);
    Py_DECREF(copy);
    return failed;
}

static long frame_bits_of(Entry *e) {
    FrameView v;
    if (frame_view(e->frame, &v) < 0) return -1;
    long bits = -1;
    if (v.remote) {
        long code = frame_dlc(e->frame);
        if (!PyErr_Occurred()) bits = bits_of(e->key, (const unsigned char *)"", 0, (int)code);
    } else {
        Py_buffer b;
        if (data_bytes(v.data, &b) == 0) {
            bits = bits_of(e->key, b.buf, b.len, (int)b.len);
            PyBuffer_Release(&b);
        }
    }
    frame_release(&v);
    return bits;
}

static int window(WireObject *self, Py_ssize_t w) {
    if (grow((void **)&self->windows, &self->cap_windows, w + 1, sizeof(double))) return -1;
    while (self->n_windows <= w) self->windows[self->n_windows++] = 0.0;
    return 0;
}

/* The bus carried from the start of tick to the next one. */
static int carry(WireObject *self, long long tick, PyObject *log) {
    double tick_bits = self->tick_bits, end = (double)(tick + 1) * tick_bits;
    Py_ssize_t w = (Py_ssize_t)(tick / self->window_ticks);
    if (window(self, w) < 0) return -1;
    double start = (double)tick * tick_bits;
    double free = self->free_at >= start ? self->free_at : start;
    Entry entry;
    int held = self->busy;
    double eof = self->eof;
    long bits = self->bits;
    if (held) entry = self->on_wire;
    Py_ssize_t i = 0, n = self->n_pending;
    long long busy = 0;
    int failed = 0;
    for (;;) {
        if (held) {
            if (eof > end) break;
            failed = deliver(self, &entry, eof, bits, tick, log);
            Py_DECREF(entry.frame);
            held = 0;
            if (failed) break;
        }
        if (free >= end || i == n) break;
        entry = self->pending[i++];
        held = 1;
        bits = frame_bits_of(&entry);
        if (bits < 0) {
            failed = 1;
            break;
        }
        free += (double)bits;
        busy += bits;
        eof = free - IFS_BITS;
    }
    self->busy = held && !failed;
    if (self->busy) {
        self->on_wire = entry;
        self->eof = eof;
        self->bits = bits;
    } else if (held) {
        Py_DECREF(entry.frame);
    }
    memmove(self->pending, self->pending + i, (n - i) * sizeof(Entry));
    self->n_pending = n - i;
    if (failed) return -1;
    double over = free > end ? free - end : 0.0;
    self->windows[w] += (double)busy + self->overhang - over;
    self->overhang = over;
    self->free_at = free;
    return 0;
}

/* advance(tick, sent, log): the frames sent in tick ((frame, sender) pairs, taken out of
 * the list) queued, then the bus carried to the next tick, delivering into log. */
static PyObject *Wire_advance(WireObject *self, PyObject *const *args, Py_ssize_t nargs) {
    if (nargs != 3 || !PyList_CheckExact(args[1]) || !PyList_CheckExact(args[2])) {
        PyErr_SetString(PyExc_TypeError, "advance(tick, sent: list, log: list)");
        return NULL;
    }
    long long tick = PyLong_AsLongLong(args[0]);
    if (tick == -1 && PyErr_Occurred()) return NULL;
    PyObject *sent = args[1], *log = args[2];
    Py_ssize_t n = PyList_GET_SIZE(sent), old = self->n_pending;
    PyObject *taken = PyList_GetSlice(sent, 0, n);
    int failed = taken == NULL || PyList_SetSlice(sent, 0, n, NULL) < 0;
    self->tick = tick;
    for (Py_ssize_t i = 0; i < n && !failed; i++) {
        PyObject *pair = PyList_GET_ITEM(taken, i);
        if (!PyTuple_CheckExact(pair) || PyTuple_GET_SIZE(pair) != 2) {
            PyErr_SetString(PyExc_TypeError, "sent holds (frame, sender) pairs");
            failed = 1;
        } else {
            failed = enqueue(self, PyTuple_GET_ITEM(pair, 0), PyTuple_GET_ITEM(pair, 1), log) < 0;
        }
    }
    if (!failed) failed = merge_pending(self, old) < 0;
    Py_XDECREF(taken);
    self->tick = tick + 1;
    if (failed || carry(self, tick, log) < 0) return NULL;
    Py_RETURN_NONE;
}

static PyObject *entry_tuple(Entry *e) {
    return Py_BuildValue("(KOOL)", e->key, e->frame, Py_None, e->tick);
}

/* state() -> (tick, rows {key: (frames, bits, latency, latency_max, delayed, dropped)},
 * pending [(key, frame, None, tick)], on_wire or None, free_at, overhang, windows) */
static PyObject *Wire_state(WireObject *self, PyObject *unused) {
    PyObject *rows = PyDict_New(), *pending = PyList_New(0), *windows = PyList_New(0);
    PyObject *out = NULL, *wire = Py_NewRef(Py_None);
    if (rows == NULL || pending == NULL || windows == NULL) goto done;
    for (Py_ssize_t i = 0; i < self->n_rows; i++) { /* in the order the keys were first met */
        Row *r = &self->rows[i];
        PyObject *key = PyLong_FromUnsignedLongLong(r->key);
        PyObject *row = Py_BuildValue("(LLddLL)", r->frames, r->bits, r->latency,
                                      r->latency_max, r->delayed, r->dropped);
        int bad = key == NULL || row == NULL || PyDict_SetItem(rows, key, row) < 0;
        Py_XDECREF(key);
        Py_XDECREF(row);
        if (bad) goto done;
    }
    for (Py_ssize_t i = 0; i < self->n_pending; i++) {
        PyObject *e = entry_tuple(&self->pending[i]);
        if (e == NULL || PyList_Append(pending, e) < 0) {
            Py_XDECREF(e);
            goto done;
        }
        Py_DECREF(e);
    }
    for (Py_ssize_t i = 0; i < self->n_windows; i++) {
        PyObject *x = PyFloat_FromDouble(self->windows[i]);
        if (x == NULL || PyList_Append(windows, x) < 0) {
            Py_XDECREF(x);
            goto done;
        }
        Py_DECREF(x);
    }
    if (self->busy) {
        Py_SETREF(wire, Py_BuildValue("(NdL)", entry_tuple(&self->on_wire), self->eof,
                                      (long long)self->bits));
        if (wire == NULL) goto done;
    }
    out = Py_BuildValue("(LOOOddO)", self->tick, rows, pending, wire, self->free_at,
                        self->overhang, windows);
done:
    Py_XDECREF(rows);
    Py_XDECREF(pending);
    Py_XDECREF(windows);
    Py_XDECREF(wire);
    return out;
}

static PyMethodDef Wire_methods[] = {
    {"advance", (PyCFunction)(void (*)(void))Wire_advance, METH_FASTCALL,
     "advance(tick, sent, log): a tick's frames queued, the bus carried to the next tick"},
    {"state", (PyCFunction)Wire_state, METH_NOARGS, "the bus's state, for the run summary"},
    {NULL, NULL, 0, NULL},
};

PyTypeObject WireType = {
    PyVarObject_HEAD_INIT(NULL, 0).tp_name = "cosim._kernel.Wire",
    .tp_basicsize = sizeof(WireObject),
    .tp_dealloc = (destructor)Wire_dealloc,
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "Wire(bitrate, dt, tx_buffers, window_ticks, error_type, remote_copy): the "
              "timed bus of an in-process channel",
    .tp_methods = Wire_methods,
    .tp_new = Wire_new,
};
