/* bits.h: the frame-length loop, for the parts that time frames on the wire. */
#ifndef RBS_BITS_H
#define RBS_BITS_H
/* A frame's bits (>= 0), or -1 with an error set; at most 8 data bytes. */
long bits_of(unsigned long long key, const unsigned char *data, Py_ssize_t n, int dlc);
#endif
