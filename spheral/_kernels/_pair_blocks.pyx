# Blocks of a pair list, for the pair passes that run on several threads with the same
# sums whatever the thread count.
#
# The pairs (i, j) come sorted by i, each once, i internal and j > i internal or a ghost
# (ConnectivityMap.pairs, in the flat numbering of spheral.physics.hydro._layout). A pass
# adds each pair into node i and node j. Rows that take no sums -- the ghosts: their pair
# sums are incomplete and nothing reads them, the boundaries fill their values -- are
# skipped by the blocked passes.
#
# The rows are cut into blocks of S consecutive rows (S about the span j - i of 90% of the
# pairs, at least MIN_ROWS), and a block holds the pairs whose i is in it. Two blocks
# conflict when their pairs write rows of a common block. The blocks are coloured in
# order, each with the smallest colour no conflicting earlier block has, so blocks of one
# colour write disjoint rows. A pass runs the colours one after the other, the blocks of
# a colour on any threads in any order. Every row then receives its contributions in the
# same order for every thread count -- block by block in colour order, each block's in
# pair order -- so the sums are the same bit for bit on 1, 2 or 3 threads. They differ
# from one pass over all pairs only by round-off (the order in which a row gets the sums
# of different blocks).
#
# One node list in lattice or sorted order gives two colours (each block writes its own
# rows and the next block's); the pairs between two node lists (far apart in the flat
# numbering), or a Morton curve's jumps, add conflicts and colours where they occur. The
# blocks depend only on the pairs, the ghost rows and MIN_ROWS, never on the thread count.
#
# The schedule is one int64 array: nb, the number of colours nc, the nb + 1 pair offsets
# of the blocks, the nb blocks ordered by colour, the nc + 1 offsets of each colour in
# that order.

from libc.stdint cimport int64_t, uint64_t
from libc.stdlib cimport malloc, free, calloc

import numpy as np

#: fewest rows per block: a block is a few thousand pairs at least, so the per-block
#: work (a copy of the pass's arguments, a thread hand-off) stays negligible
MIN_ROWS = 2048

cdef extern from *:
    """
    static inline int sph_log2(unsigned long long v) { return 63 - __builtin_clzll(v); }
    #ifdef _OPENMP
    #define SPH_HAVE_OPENMP 1
    #else
    #define SPH_HAVE_OPENMP 0
    #endif
    """
    int SPH_HAVE_OPENMP
    int sph_log2(unsigned long long v) noexcept nogil


def openmp():
    """True if the pair passes were compiled with OpenMP (else they run on one thread)."""
    return bool(SPH_HAVE_OPENMP)


cdef enum:
    _MAX_COLOURS = 64           # a bit per colour; more: no schedule (one unblocked pass)


def pair_blocks(const int64_t[::1] pi, const int64_t[::1] pj, const unsigned char[::1] ghost,
                Py_ssize_t min_rows=MIN_ROWS):
    """The schedule of the blocked passes (int64 array, see the module header), or None
    when the pairs cannot be blocked: a pair whose i is a ghost (ghost-ghost
    connectivity), pairs not sorted by i, a summed j not above its i, or more than 64
    colours.

    ``ghost`` (uint8, one per row) is 1 for the rows that take no pair sums.
    """
    cdef Py_ssize_t npairs = pi.shape[0], n = ghost.shape[0], k, b, nb, S, c, t, r
    cdef int64_t i, j, prev = -1, span
    cdef bint ok = True
    cdef int64_t hist[64]
    cdef int64_t summed = 0, acc = 0, q = 1, nc = 0
    cdef int bit
    if pj.shape[0] != npairs:
        raise ValueError(f"pair_blocks: pi has {npairs} pairs, pj {pj.shape[0]}")
    if min_rows < 1:
        raise ValueError(f"pair_blocks: min_rows must be >= 1, got {min_rows}")
    for bit in range(64):
        hist[bit] = 0
    with nogil:
        for k in range(npairs):
            i = pi[k]
            j = pj[k]
            if i < prev or i < 0 or i >= n or j < 0 or j >= n or ghost[i]:
                ok = False
                break
            prev = i
            if not ghost[j]:
                if j <= i:
                    ok = False
                    break
                hist[sph_log2(j - i)] += 1
                summed += 1
        if ok:
            # S: the longest span in the octave [2^b, 2^(b+1)) that holds the 90th
            # percentile of the summed pairs' spans, plus one
            for bit in range(64):
                acc += hist[bit]
                if 10 * acc >= 9 * summed:
                    break
            if summed:
                for k in range(npairs):
                    j = pj[k]
                    if not ghost[j]:
                        span = j - pi[k]
                        if sph_log2(span) == bit and span + 1 > q:
                            q = span + 1
    if not ok:
        return None
    S = max(min_rows, q)
    nb = max(1, (n + S - 1) // S)
    start = np.empty(nb + 1, dtype=np.int64)
    colour = np.empty(nb, dtype=np.int64)
    cdef int64_t[::1] st = start, col = colour
    cdef uint64_t* used = <uint64_t*> calloc(nb, sizeof(uint64_t))
    cdef int64_t* stamp = <int64_t*> malloc(nb * sizeof(int64_t))
    cdef int64_t* touched = <int64_t*> malloc(nb * sizeof(int64_t))
    cdef Py_ssize_t nt
    cdef uint64_t mask
    if used == NULL or stamp == NULL or touched == NULL:
        free(used)
        free(stamp)
        free(touched)
        raise MemoryError("pair_blocks: cannot allocate the colouring scratch")
    with nogil:
        k = 0
        st[0] = 0
        for b in range(1, nb):
            while k < npairs and pi[k] < b * S:
                k += 1
            st[b] = k
        st[nb] = npairs
        for b in range(nb):
            stamp[b] = -1
        for b in range(nb):
            # the row blocks this block writes: its own, and those of its summed j
            nt = 0
            stamp[b] = b
            touched[nt] = b
            nt += 1
            for k in range(st[b], st[b + 1]):
                j = pj[k]
                if ghost[j]:
                    continue
                r = j // S
                if stamp[r] != b:
                    stamp[r] = b
                    touched[nt] = r
                    nt += 1
            mask = 0
            for t in range(nt):
                mask |= used[touched[t]]
            c = 0
            while c < _MAX_COLOURS and (mask >> c) & 1:
                c += 1
            if c == _MAX_COLOURS:
                ok = False
                break
            col[b] = c
            if c + 1 > nc:
                nc = c + 1
            for t in range(nt):
                used[touched[t]] |= (<uint64_t> 1) << c
    free(used)
    free(stamp)
    free(touched)
    if not ok:
        return None
    order = np.argsort(colour, kind="stable").astype(np.int64)
    phase = np.searchsorted(colour[order], np.arange(nc + 1)).astype(np.int64)
    return np.concatenate([np.array([nb, nc], dtype=np.int64), start, order, phase])


def describe(blocks):
    """``(start, order, phase)`` of a schedule: the blocks' pair offsets, the blocks by
    colour and each colour's offsets in that order."""
    nb, nc = int(blocks[0]), int(blocks[1])
    start = blocks[2:3 + nb]
    order = blocks[3 + nb:3 + 2 * nb]
    phase = blocks[3 + 2 * nb:4 + 2 * nb + nc]
    return start, order, phase


def widest_phase(blocks):
    """The most blocks of one colour (the most threads a pass can use)."""
    _, _, phase = describe(blocks)
    return int(np.diff(phase).max())
