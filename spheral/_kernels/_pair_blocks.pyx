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
from cython.parallel cimport prange, threadid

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
    _TOUCH_CAP = 16             # row blocks of a block's writes kept per block (else again)


cdef Py_ssize_t _touched(const int64_t* pj, const unsigned char* ghost, Py_ssize_t k0,
                         Py_ssize_t k1, Py_ssize_t b, Py_ssize_t S, int64_t* stamp,
                         int64_t* out, Py_ssize_t cap) noexcept nogil:
    # the row blocks block b's pairs k0 .. k1 - 1 write (its own, and those of its summed
    # j) into out, each once (stamp: per row block, the last block that listed it); their
    # number, or -1 when there are more than cap
    cdef Py_ssize_t k, nt = 1
    cdef int64_t j, r
    stamp[b] = b
    out[0] = b
    for k in range(k0, k1):
        j = pj[k]
        if ghost[j]:
            continue
        r = j // S
        if stamp[r] != b:
            if nt == cap:
                return -1
            stamp[r] = b
            out[nt] = r
            nt += 1
    return nt


cdef Py_ssize_t _first_at_least(const int64_t* pi, Py_ssize_t n, int64_t v) noexcept nogil:
    # the first k with pi[k] >= v in the sorted pi[0:n] (n when none)
    cdef Py_ssize_t lo = 0, hi = n, mid
    while lo < hi:
        mid = lo + (hi - lo) // 2
        if pi[mid] < v:
            lo = mid + 1
        else:
            hi = mid
    return lo


cdef int _scan(const int64_t* pi, const int64_t* pj, const unsigned char* ghost,
               Py_ssize_t n, Py_ssize_t k0, Py_ssize_t k1, int64_t* hist,
               int64_t* longest) noexcept nogil:
    # pairs k0 .. k1 - 1: 1 when they cannot be blocked (see pair_blocks), else the
    # histogram of the summed pairs' spans j - i by octave and the longest span of each
    # octave
    cdef Py_ssize_t k
    cdef int64_t i, j, span
    cdef int bit
    for k in range(k0, k1):
        i = pi[k]
        j = pj[k]
        if (k > 0 and i < pi[k - 1]) or i < 0 or i >= n or j < 0 or j >= n or ghost[i]:
            return 1
        if not ghost[j]:
            if j <= i:
                return 1
            span = j - i
            bit = sph_log2(span)
            hist[bit] += 1
            if span > longest[bit]:
                longest[bit] = span
    return 0


def pair_blocks(const int64_t[::1] pi, const int64_t[::1] pj, const unsigned char[::1] ghost,
                Py_ssize_t min_rows=MIN_ROWS, int nthreads=1):
    """The schedule of the blocked passes (int64 array, see the module header), or None
    when the pairs cannot be blocked: a pair whose i is a ghost (ghost-ghost
    connectivity), pairs not sorted by i, a summed j not above its i, or more than 64
    colours.

    ``ghost`` (uint8, one per row) is 1 for the rows that take no pair sums. The scan of
    the pairs and the listing of the row blocks each block writes run on up to
    ``nthreads`` threads; the schedule is the same for any count.
    """
    cdef Py_ssize_t npairs = pi.shape[0], n = ghost.shape[0], k, b, nb, S, c, t
    cdef Py_ssize_t nchunk = nthreads if nthreads > 1 and npairs > 0 else 1
    cdef bint ok = True
    cdef int64_t hist[64]
    cdef int64_t longest[64]
    cdef int64_t summed = 0, acc = 0, q = 1, nc = 0
    cdef int bit
    if pj.shape[0] != npairs:
        raise ValueError(f"pair_blocks: pi has {npairs} pairs, pj {pj.shape[0]}")
    if min_rows < 1:
        raise ValueError(f"pair_blocks: min_rows must be >= 1, got {min_rows}")
    cdef int64_t* chist = <int64_t*> calloc(2 * 64 * nchunk, sizeof(int64_t))
    cdef int* cbad = <int*> calloc(nchunk, sizeof(int))
    if chist == NULL or cbad == NULL:
        free(chist)
        free(cbad)
        raise MemoryError("pair_blocks: cannot allocate the scan scratch")
    cdef const int64_t* ppi = &pi[0] if npairs > 0 else NULL
    cdef const int64_t* ppj = &pj[0] if npairs > 0 else NULL
    cdef const unsigned char* pg = &ghost[0] if n > 0 else NULL
    with nogil:
        if nchunk > 1:
            for c in prange(nchunk, num_threads=nthreads, schedule="static", chunksize=1):
                cbad[c] = _scan(ppi, ppj, pg, n, (c * npairs) // nchunk,
                                ((c + 1) * npairs) // nchunk, chist + 128 * c,
                                chist + 128 * c + 64)
        else:
            cbad[0] = _scan(ppi, ppj, pg, n, 0, npairs, chist, chist + 64)
        for bit in range(64):
            hist[bit] = 0
            longest[bit] = 0
        for c in range(nchunk):
            ok = ok and not cbad[c]
            for bit in range(64):
                hist[bit] += chist[128 * c + bit]
                if chist[128 * c + 64 + bit] > longest[bit]:
                    longest[bit] = chist[128 * c + 64 + bit]
        for bit in range(64):
            summed += hist[bit]
        if ok:
            # S: the longest span in the octave [2^b, 2^(b+1)) that holds the 90th
            # percentile of the summed pairs' spans, plus one
            for bit in range(64):
                acc += hist[bit]
                if 10 * acc >= 9 * summed:
                    break
            if summed:
                q = longest[bit] + 1
    free(chist)
    free(cbad)
    if not ok:
        return None
    S = max(min_rows, q)
    nb = max(1, (n + S - 1) // S)
    start = np.empty(nb + 1, dtype=np.int64)
    colour = np.empty(nb, dtype=np.int64)
    cdef int64_t[::1] st = start, col = colour
    cdef Py_ssize_t nthr = nthreads if nthreads > 1 and nb > 1 else 1
    cdef uint64_t* used = <uint64_t*> calloc(nb, sizeof(uint64_t))
    cdef int64_t* stamp = <int64_t*> malloc(nthr * nb * sizeof(int64_t))
    cdef int64_t* touched = <int64_t*> malloc(nb * sizeof(int64_t))
    cdef int64_t* lists = <int64_t*> malloc(nb * _TOUCH_CAP * sizeof(int64_t))
    cdef Py_ssize_t* nlist = <Py_ssize_t*> malloc(nb * sizeof(Py_ssize_t))
    cdef Py_ssize_t nt
    cdef const int64_t* tl
    cdef uint64_t mask
    if used == NULL or stamp == NULL or touched == NULL or lists == NULL or nlist == NULL:
        free(used)
        free(stamp)
        free(touched)
        free(lists)
        free(nlist)
        raise MemoryError("pair_blocks: cannot allocate the colouring scratch")
    with nogil:
        st[0] = 0
        for b in range(1, nb):
            st[b] = _first_at_least(ppi, npairs, b * S)
        st[nb] = npairs
        for b in range(nthr * nb):
            stamp[b] = -1
        # the row blocks each block writes, block by block on the threads; then the
        # colours in block order
        if nthr > 1:
            for b in prange(nb, num_threads=nthr, schedule="static"):
                nlist[b] = _touched(ppj, pg, st[b], st[b + 1], b, S, stamp + threadid() * nb,
                                    lists + b * _TOUCH_CAP, _TOUCH_CAP)
        else:
            for b in range(nb):
                nlist[b] = _touched(ppj, pg, st[b], st[b + 1], b, S, stamp,
                                    lists + b * _TOUCH_CAP, _TOUCH_CAP)
        for b in range(nb):
            nt = nlist[b]
            tl = lists + b * _TOUCH_CAP
            if nt < 0:
                # more than _TOUCH_CAP: listed again in full
                for k in range(nb):
                    stamp[k] = -1
                nt = _touched(ppj, pg, st[b], st[b + 1], b, S, stamp, touched, nb)
                tl = touched
            mask = 0
            for t in range(nt):
                mask |= used[tl[t]]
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
                used[tl[t]] |= (<uint64_t> 1) << c
    free(used)
    free(stamp)
    free(touched)
    free(lists)
    free(nlist)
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
