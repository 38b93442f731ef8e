/* ticks.c: the TICK datagrams of a multi-process run's lockstep, as
 * cosim/transports/lockstep/wire.py packs and reads them and peer.py waits for them.
 *
 *   gather        the TICKs of one tick from the participants awaited, read off the lockstep
 *                 socket until all are in, the time is up or a datagram of any other kind
 *                 comes (handed back for the Python code to take in)
 *   tick_frames   the frames of a TICK's sections but one sender's, of the standard IDs
 *                 wanted, made as make_frame makes them, in canonical order
 *   tick_records  the 14-byte records of a tick's frames
 *
 * Where the Python code would raise (a malformed payload, a frame no TICK carries), the
 * reading and packing functions give None and the caller runs the Python code, which raises
 * as it always has. */
#include "kernel.h"

#include <errno.h>
#include <math.h>
#include <poll.h>
#include <string.h>
#include <sys/socket.h>
#include <time.h>

#define HEADER 32
#define KIND_TICK 5
#define RECORD 14
#define SECTION 7
#define DIGEST 0xFF
#define EXTENDED 0x80000000u
#define REMOTE 0x40000000u
#define ERROR 0x20000000u
#define ID_MASK 0x1FFFFFFFu
#define MAX_DATAGRAM 65535
#define MAX_FRAMES 512 /* a tick of more goes the Python way */

static unsigned char datagram[MAX_DATAGRAM];

/* The little-endian unsigned integer of n bytes at p (n <= 8). */
static unsigned long long le(const unsigned char *p, int n) {
    unsigned long long v = 0;
    for (int i = n - 1; i >= 0; i--) v = v << 8 | p[i];
    return v;
}

static double now(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + ts.tv_nsec * 1e-9;
}

/* One datagram taken: into box if it is the TICK awaited from a sender still awaited (1),
 * dropped if that sender's is already in (0), else onto others (0); -1 an error is set. */
static int take(const unsigned char *d, Py_ssize_t n, unsigned long long run,
                unsigned long tick, const unsigned char *want, PyObject *box, PyObject *others) {
    int ours = n >= HEADER && memcmp(d, "RBS1", 4) == 0 && d[4] == KIND_TICK &&
               n == HEADER + (Py_ssize_t)le(d + 30, 2) && le(d + 8, 8) == run &&
               le(d + 16, 4) == tick && want[d[5]];
    if (!ours) {
        PyObject *raw = PyBytes_FromStringAndSize((const char *)d, n);
        if (raw == NULL) return -1;
        int r = PyList_Append(others, raw);
        Py_DECREF(raw);
        return r;
    }
    PyObject *sender = PyLong_FromLong(d[5]);
    if (sender == NULL) return -1;
    int have = PyDict_Contains(box, sender);
    if (have != 0) {
        Py_DECREF(sender);
        return have < 0 ? -1 : 0;
    }
    PyObject *entry = Py_BuildValue("(ky#)", (unsigned long)le(d + 28, 2), (const char *)d + HEADER,
                                    n - HEADER);
    int r = entry == NULL ? -1 : PyDict_SetItem(box, sender, entry);
    Py_XDECREF(entry);
    Py_DECREF(sender);
    return r < 0 ? -1 : 1;
}

/* gather(fd, timeout, run, tick, want, box): others. ``want``: 256 bytes, non-zero at the
 * senders awaited; ``box``: {sender: (count, payload)}, filled in. Reads every datagram
 * waiting, then waits for more until every sender awaited is in box, a datagram of any
 * other kind has come or ``timeout`` seconds have passed; returns those others, in the
 * order read. */
PyObject *ticks_gather(PyObject *module, PyObject *const *args, Py_ssize_t nargs) {
    if (nargs != 6 || !PyBytes_Check(args[4]) || PyBytes_GET_SIZE(args[4]) != 256 ||
        !PyDict_Check(args[5])) {
        PyErr_SetString(PyExc_TypeError, "gather(fd, timeout, run, tick, want, box)");
        return NULL;
    }
    int fd = (int)PyLong_AsLong(args[0]);
    double timeout = PyFloat_AsDouble(args[1]);
    unsigned long long run = PyLong_AsUnsignedLongLong(args[2]);
    unsigned long tick = PyLong_AsUnsignedLong(args[3]);
    if (PyErr_Occurred()) return NULL;
    const unsigned char *want = (const unsigned char *)PyBytes_AS_STRING(args[4]);
    PyObject *box = args[5];
    Py_ssize_t need = 0;
    for (int s = 0; s < 256; s++) {
        if (!want[s]) continue;
        PyObject *key = PyLong_FromLong(s);
        int have = key == NULL ? -1 : PyDict_Contains(box, key);
        Py_XDECREF(key);
        if (have < 0) return NULL;
        need += !have;
    }
    PyObject *others = PyList_New(0);
    if (others == NULL) return NULL;
    double deadline = now() + timeout;
    for (;;) {
        ssize_t n = recv(fd, datagram, sizeof datagram, MSG_DONTWAIT);
        if (n >= 0) {
            int r = take(datagram, n, run, tick, want, box, others);
            if (r < 0) goto fail;
            need -= r;
            continue;
        }
        if (errno == EINTR) {
            if (PyErr_CheckSignals() < 0) goto fail;
            continue;
        }
        if (errno != EAGAIN && errno != EWOULDBLOCK) {
            PyErr_SetFromErrno(PyExc_OSError);
            goto fail;
        }
        double left = deadline - now();
        if (need == 0 || PyList_GET_SIZE(others) > 0 || left <= 0) break;
        struct pollfd p = {fd, POLLIN, 0};
        int ready;
        Py_BEGIN_ALLOW_THREADS
        ready = poll(&p, 1, (int)ceil(left * 1e3));
        Py_END_ALLOW_THREADS
        if (ready < 0 && errno == EINTR) {
            if (PyErr_CheckSignals() < 0) goto fail;
        } else if (ready < 0) {
            PyErr_SetFromErrno(PyExc_OSError);
            goto fail;
        }
    }
    return others;
fail:
    Py_DECREF(others);
    return NULL;
}

typedef struct {
    unsigned long id;
    PyObject *frame;
} Taken;

/* A record's frame, as wire.read_frames makes it: NULL with no error set where the Python
 * code raises. */
static PyObject *record_frame(const unsigned char *r, PyObject *t) {
    unsigned long word = (unsigned long)le(r, 4);
    unsigned n = r[5];
    if (n == DIGEST) return NULL;
    PyObject *id = PyLong_FromUnsignedLong(word & ID_MASK);
    if (id == NULL) return NULL;
    PyObject *f = frame_new(t, id, word & EXTENDED ? Py_True : Py_False, r + 6, n > 8 ? 8 : n);
    Py_DECREF(id);
    if (f == NULL || !(word & (REMOTE | ERROR))) return f;
    PyObject *dlc = PyLong_FromLong(r[4]);
    if (dlc == NULL ||
        PyObject_SetAttrString(f, "is_remote_frame", word & REMOTE ? Py_True : Py_False) < 0 ||
        PyObject_SetAttrString(f, "is_error_frame", word & ERROR ? Py_True : Py_False) < 0 ||
        PyObject_SetAttrString(f, "dlc", dlc) < 0) {
        Py_XDECREF(dlc);
        Py_DECREF(f);
        return NULL;
    }
    Py_DECREF(dlc);
    return f;
}

static PyObject *none_unless_error(void) {
    if (PyErr_Occurred()) return NULL;
    Py_RETURN_NONE;
}

/* tick_frames(payload, count, skip, wanted, t): the frames of the ``count`` sections of a
 * TICK payload but sender ``skip``'s, of the standard IDs ``wanted`` (256 bytes, bit i of
 * byte i / 8 for ID i; None: all) and every extended one, stamped ``t``, in canonical order
 * (by ID, stable); None where wire.read_sections or wire.read_frames would raise. */
PyObject *ticks_frames(PyObject *module, PyObject *const *args, Py_ssize_t nargs) {
    if (nargs != 5 || !PyBytes_Check(args[0]) ||
        (args[3] != Py_None && (!PyBytes_Check(args[3]) || PyBytes_GET_SIZE(args[3]) != 256))) {
        PyErr_SetString(PyExc_TypeError, "tick_frames(payload, count, skip, wanted, t)");
        return NULL;
    }
    if (!frames_ready()) Py_RETURN_NONE;
    const unsigned char *p = (const unsigned char *)PyBytes_AS_STRING(args[0]);
    Py_ssize_t size = PyBytes_GET_SIZE(args[0]), pos = 0;
    long count = PyLong_AsLong(args[1]), skip = PyLong_AsLong(args[2]);
    if (PyErr_Occurred()) return NULL;
    const unsigned char *wanted =
        args[3] == Py_None ? NULL : (const unsigned char *)PyBytes_AS_STRING(args[3]);
    Taken taken[MAX_FRAMES];
    Py_ssize_t got = 0;
    for (long s = 0; s < count; s++) {
        if (pos + SECTION > size) goto bad;
        long sender = p[pos], frames = (long)le(p + pos + 1, 2);
        Py_ssize_t bytes = (Py_ssize_t)le(p + pos + 3, 4), start = pos + SECTION;
        pos = start + bytes;
        if (pos > size) goto bad; /* Python slices short and then finds the frames do not fill */
        if (sender == skip) continue;
        if (bytes != frames * RECORD) goto bad;
        for (long i = 0; i < frames; i++) {
            const unsigned char *r = p + start + i * RECORD;
            unsigned long word = (unsigned long)le(r, 4), id = word & ID_MASK;
            if (wanted && !(word & EXTENDED) && (id >= 2048 || !(wanted[id >> 3] >> (id & 7) & 1)))
                continue;
            if (got == MAX_FRAMES) goto bad;
            PyObject *f = record_frame(r, args[4]);
            if (f == NULL) goto bad;
            Py_ssize_t j = got++;
            for (; j > 0 && taken[j - 1].id > id; j--) taken[j] = taken[j - 1];
            taken[j].id = id;
            taken[j].frame = f;
        }
    }
    if (pos != size) goto bad;
    PyObject *out = PyList_New(got);
    if (out == NULL) goto bad;
    for (Py_ssize_t i = 0; i < got; i++) PyList_SET_ITEM(out, i, taken[i].frame);
    return out;
bad:
    for (Py_ssize_t i = 0; i < got; i++) Py_DECREF(taken[i].frame);
    return none_unless_error();
}

/* One frame's record into r: 1 done, 0 the Python code raises (no error is set). */
static int pack_record(PyObject *frame, unsigned char *r) {
    FrameView v;
    if (frame_view(frame, &v) < 0) {
        PyErr_Clear(); /* the Python code raises it again */
        return 0;
    }
    Py_buffer b;
    int ok = 0;
    unsigned long long id = PyLong_AsUnsignedLongLongMask(v.arbitration_id);
    if (!PyErr_Occurred() && data_bytes(v.data, &b) == 0) {
        long dlc = frame_dlc(frame);
        if (b.len <= 8 && dlc >= 0 && dlc <= 255) {
            unsigned long word = (unsigned long)(id & ID_MASK);
            word |= (v.extended ? EXTENDED : 0) | (v.remote ? REMOTE : 0) | (v.error ? ERROR : 0);
            for (int i = 0; i < 4; i++) r[i] = (unsigned char)(word >> (8 * i));
            r[4] = (unsigned char)dlc;
            r[5] = (unsigned char)b.len;
            memset(r + 6, 0, 8);
            memcpy(r + 6, b.buf, (size_t)b.len);
            ok = 1;
        }
        PyBuffer_Release(&b);
    }
    frame_release(&v);
    PyErr_Clear(); /* whatever the attributes raised, the Python code raises again */
    return ok;
}

/* tick_records(frames): the records of a TICK's frames (wire.frames_payload, carried), or
 * None where it would raise. */
PyObject *ticks_records(PyObject *module, PyObject *frames) {
    PyObject *seq = PySequence_Fast(frames, "tick_records(frames): a sequence of frames");
    if (seq == NULL) return NULL;
    Py_ssize_t n = PySequence_Fast_GET_SIZE(seq);
    PyObject *out = PyBytes_FromStringAndSize(NULL, n * RECORD);
    if (out == NULL) goto done;
    unsigned char *r = (unsigned char *)PyBytes_AS_STRING(out);
    for (Py_ssize_t i = 0; i < n; i++) {
        if (!pack_record(PySequence_Fast_GET_ITEM(seq, i), r + i * RECORD)) {
            Py_SETREF(out, Py_NewRef(Py_None));
            break;
        }
    }
done:
    Py_DECREF(seq);
    return out;
}
