/* map.h: a small open-addressing hash table of the compiled helper, keyed by two 64-bit
 * words, holding three 64-bit values: the timed bus's queues and rows, and the headers of
 * the frame-length loop, looked up per frame without making Python objects. */
#ifndef RBS_MAP_H
#define RBS_MAP_H

#include <stddef.h>
#include <stdint.h>

typedef struct {
    uint64_t a, b;
    int64_t v[3];
    int used;
} MapSlot;

typedef struct {
    MapSlot *slots;
    size_t cap, n; /* cap: a power of two, or 0 */
} Map;

/* The values of (a, b), or NULL. */
int64_t *map_get(const Map *m, uint64_t a, uint64_t b);
/* Puts (a, b) -> v; 0 done, -1 out of memory (a Python MemoryError set). */
int map_put(Map *m, uint64_t a, uint64_t b, const int64_t v[3]);
void map_free(Map *m);

#endif
