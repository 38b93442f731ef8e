/* map.c: see map.h */
#include "kernel.h"

#include <string.h>

#include "map.h"

static size_t slot_of(uint64_t a, uint64_t b, size_t cap) {
    uint64_t h = (a * 0x9E3779B97F4A7C15ULL) ^ (b + 0x632BE59BD9B4E019ULL + (a << 6) + (a >> 2));
    h ^= h >> 31;
    h *= 0xBF58476D1CE4E5B9ULL;
    h ^= h >> 29;
    return (size_t)h & (cap - 1);
}

int64_t *map_get(const Map *m, uint64_t a, uint64_t b) {
    if (m->cap == 0) return NULL;
    for (size_t i = slot_of(a, b, m->cap);; i = (i + 1) & (m->cap - 1)) {
        MapSlot *s = &m->slots[i];
        if (!s->used) return NULL;
        if (s->a == a && s->b == b) return s->v;
    }
}

static int rehash(Map *m, size_t cap) {
    MapSlot *slots = PyMem_Calloc(cap, sizeof(MapSlot));
    if (slots == NULL) {
        PyErr_NoMemory();
        return -1;
    }
    for (size_t j = 0; j < m->cap; j++) {
        MapSlot *s = &m->slots[j];
        if (!s->used) continue;
        size_t i = slot_of(s->a, s->b, cap);
        while (slots[i].used) i = (i + 1) & (cap - 1);
        slots[i] = *s;
    }
    PyMem_Free(m->slots);
    m->slots = slots;
    m->cap = cap;
    return 0;
}

int map_put(Map *m, uint64_t a, uint64_t b, const int64_t v[3]) {
    int64_t *found = map_get(m, a, b);
    if (found != NULL) {
        memcpy(found, v, 3 * sizeof(int64_t));
        return 0;
    }
    if ((m->n + 1) * 2 > m->cap && rehash(m, m->cap ? m->cap * 2 : 64) < 0) return -1;
    size_t i = slot_of(a, b, m->cap);
    while (m->slots[i].used) i = (i + 1) & (m->cap - 1);
    MapSlot *s = &m->slots[i];
    s->a = a;
    s->b = b;
    memcpy(s->v, v, 3 * sizeof(int64_t));
    s->used = 1;
    m->n++;
    return 0;
}

void map_free(Map *m) {
    PyMem_Free(m->slots);
    m->slots = NULL;
    m->cap = m->n = 0;
}
