/* The kernel's compiled helper (the extension module cosim._kernel): what its parts share.
 *
 * Each part does, for the hot path of a run, exactly what a pure-Python function of the
 * kernel does, bit for bit; the Python code stays the reference and the fallback:
 *   codec.c   FrameCodec's encode, decode and decode_into (cosim/codec.py)
 *   frames.c  frames as cosim.frames.make_frame makes them, and their fields read back
 *   ports.c   NodeRuntime's receive fast path, its transmit loop and the in-process
 *             channel's dispatch of a tick's frames (cosim/runtime.py, cosim/lockstep.py)
 *   bits.c    a frame's length on the wire (cosim/framebits.py)
 *   wire.c    the timed bus of an in-process channel (cosim/timedbus.py)
 *   map.c     a small hash table for the two above
 *   watch.c   the bus monitor's frame counts and alive-counter checks
 *             (diagnosis/online/monitor.py)
 *   ticks.c   a multi-process lockstep's TICK datagrams read, waited for and packed
 *             (cosim/transports/lockstep/wire.py, peer.py)
 */
#ifndef RBS_KERNEL_H
#define RBS_KERNEL_H

#define PY_SSIZE_T_CLEAN
#include <Python.h>

/* codec.c */
extern PyTypeObject CodecType;
#define Codec_Check(op) Py_IS_TYPE(op, &CodecType)
/* The message's bytes into buf (its length, zeroed first): 1 done, 0 the values are not
 * ones this code takes (the caller uses the Python encoder), -1 an error is set. */
int codec_pack(PyObject *codec, PyObject *values, unsigned char *buf);
Py_ssize_t codec_length(PyObject *codec);
PyObject *codec_slow_encoder(PyObject *codec);
/* Decodes data into values: 0 done, -1 an error is set (a ValueError for a short frame). */
int codec_decode_into(PyObject *codec, const unsigned char *data, Py_ssize_t n,
                      PyObject *values);

/* frames.c */
typedef struct {
    PyObject *arbitration_id;
    PyObject *data;
    int extended, remote, error;
    int owned; /* the two above are references of the view's own */
} FrameView;
/* A frame's is_fd (0 or 1) and dlc, read as python-can's attributes: -1 on error. */
int frame_fd(PyObject *frame);
long frame_dlc(PyObject *frame);
int frames_ready(void);
/* A new frame of the registered class, as make_frame(t, id, extended, data) makes it. */
PyObject *frame_new(PyObject *t, PyObject *arbitration_id, PyObject *extended,
                    const unsigned char *data, Py_ssize_t n);
/* The fields the kernel reads of a frame (any object with python-can's attributes):
 * 0 done, -1 an error is set; frame_release after use. */
int frame_view(PyObject *frame, FrameView *view);
void frame_release(FrameView *view);
/* The bytes of a frame's data (bytes, bytearray or any buffer): 0 done, -1 error. The
 * buffer is released by buffer_release. */
int data_bytes(PyObject *data, Py_buffer *buffer);
PyObject *frames_register(PyObject *module, PyObject *args);
PyObject *frames_make(PyObject *module, PyObject *const *args, Py_ssize_t nargs);

/* ports.c */
extern PyTypeObject PortType;
extern PyTypeObject SenderType;
PyObject *ports_send_due(PyObject *module, PyObject *const *args, Py_ssize_t nargs);
PyObject *ports_dispatch(PyObject *module, PyObject *const *args, Py_ssize_t nargs);

/* watch.c */
extern PyTypeObject WatchType;
#define Watch_Check(op) Py_IS_TYPE(op, &WatchType)
/* A frame taken by a watch: 0 done, -1 an error is set. */
int watch_take(PyObject *watch, PyObject *tick, FrameView *v);

/* wire.c */
extern PyTypeObject WireType;

/* ticks.c */
PyObject *ticks_gather(PyObject *module, PyObject *const *args, Py_ssize_t nargs);
PyObject *ticks_frames(PyObject *module, PyObject *const *args, Py_ssize_t nargs);
PyObject *ticks_records(PyObject *module, PyObject *frames);

/* bits.c */
PyObject *bits_keyed(PyObject *module, PyObject *const *args, Py_ssize_t nargs);
int bits_tables(PyObject *module, PyObject *args);

#endif
