"""Neighbour search: multi-level sorted-cell grid, gather-scatter pair criterion.

Data layout
-----------
The caller (``spheral.neighbors.search``) passes every node of a DataBase in one *flat*
numbering: node lists in DataBase order, each node list's internal nodes followed by its
ghost nodes. ``offsets[k]`` is the first flat index of node list ``k`` and
``n_internal[k]`` its number of internal nodes, so flat node ``f`` in list ``k`` is a ghost
when ``f - offsets[k] >= n_internal[k]``. Positions arrive as ``x[N, dim]`` and the inverse
smoothing tensors as ``H[N, dim*dim]`` (row-major), both C-contiguous float64;
``extent[k]`` is the kernel extent of list ``k`` in units of h.

Pair criterion (Spheral's gather-scatter test, ``ConnectivityMap::computeConnectivity``):
nodes i != j interact when ``|H_i r_ij| <= extent_i`` or ``|H_j r_ij| <= extent_j``.
Every node has a bounding support radius R_i with ``|r| <= R_i`` whenever
``|H_i r| <= extent_i``: ``R_i = extent_i / H_00`` when H_i is isotropic (then
``|r|^2 <= R_i^2`` *is* the criterion), otherwise ``R_i = extent_i sigma_max(H_i^-1)``
(inflated by 1e-6) followed by the exact test ``|H_i r|^2 <= extent_i^2``.

Multi-level grid
----------------
Nodes are binned by support: level L has cubic cells of side ``s_L = s_top 2^(L-nlev+1)``
with ``s_top`` just above the largest support, and a node lives on the finest level whose
cell side still exceeds its support. All levels share one origin, so a level-L cell nests
in exactly one cell of every coarser level. Each pair is found once:

* same level: from the cell pair (C, C') with C' in the forward half of C's 3^d stencil,
  or within C; the larger support, hence the separation, is at most one cell side;
* different levels: from the finer node's cell, which visits the full 3^d stencil around
  its parent cell on every coarser non-empty level; the coarser node's support is at
  most that level's cell side.

The work is linear in N for any spread of h: a 100:1 range of h needs at most
``ceil(log2 100) + 1 = 8`` levels, and no node is compared with more than the 3^d
neighbour cells of each level, instead of the quadratic blow-up of cells keyed to the
largest h when small-h nodes cluster. Nodes sorted into cells (one record per node,
Morton order): ``_neighbors_cells.pxd``.

Cell tables
-----------
Each cell visits up to 3^d cells per level, most of them empty on the levels where it
has no nodes, so every lookup, empty or not, must cost O(1). Uniform h (one level whose
Morton codes span at most ~4N values) has one dense table indexed by Morton code.
Otherwise each level has its own table: a *box* table (a row-major array over the box
of the level's occupied cells, when that box holds at most ``BOX_FACTOR`` = 16 times its
cells, as the slabs of a smoothly varying h do), or a *hashed* one for sparse levels
(open addressing at load factor at most 1/2, slot from the high bits of the full key
times 2^64 / phi). Lookups outside a level's box are answered before any table read.
The statistics ``lookups``, ``table_reads`` and ``probes`` (table entries read) count
them: one entry per read for box tables, 1.5-2.5 on average for hashed ones.
``cell_tables`` forces the hashed tables to test and measure them.

Pair search
-----------
A cell pair farther apart than any support in it is skipped. For each cell, the nodes of
the neighbour cells whose pairs with it take the fast path (all isotropic) are copied into one contiguous *neighbourhood* (struct-of-arrays),
keeping only nodes within reach of the cell's box; the cell's own nodes come first, the
3D upper layer last in bins of z (``Hood``). Each node of the cell then runs one
vectorisable loop computing ``r^2 - max(R_a^2, R_b^2)`` over its contiguous run of
candidates, one branch-free compaction and one hand-off of the accepted pairs: a few
loops per node instead of a few per cell pair. The scoring and compaction run four
candidates at a time in SSE2 (the x86-64 baseline) or eight at a time in AVX2 on
processors that have it, picked at import (``spheral._kernels._simd``); every path compares the
same rounded numbers, so the pairs do not depend on the path. In 1D the forward neighbour cell follows
each cell in sorted order, so a node's candidates are the records after it
(``_sweep_1d``). Other cell pairs take the general loop (``_block_general``) with the
exact anisotropic test and the ghost-ghost rule. When ghost-ghost pairs are not wanted,
two cells holding ghosts only (or such a cell with itself) are skipped, and cells with
ghosts on both sides still take the fast path: a ghost node's accepted candidates then
lose their ghosts before the hand-off.

Output
------
The unique pairs, each once, oriented so that ``i`` is the internal node of an
internal-ghost pair and otherwise the smaller flat index (the smaller owner key), sorted
by (i, j), plus the row pointer of that list by ``i`` (an upper-triangle CSR). Each pair
goes from the search into the bucket of its owner's block of flat indices, and every
block is sorted in cache and written front to back (``_neighbors_sink.pxd``).
Ghost-ghost pairs are kept only when ``ghost_pairs`` is set. Scratch memory (records, cell
tables, neighbourhoods, pair buckets) is kept between calls so that rebuilding every step
reuses mapped pages; the returned arrays come from ``_neighbors_pool``.

Threads
-------
With ``nthreads`` > 1 (and enough estimated pairs) the occupied cells are cut into runs of
about equal node counts, several per thread, which the threads take in turn; each thread
has its own neighbourhood, candidate buffers and pair sink, all with the same blocks of
owners. The block sort then takes the blocks on the threads, each block reading its
bucket of every sink and writing where the blocks before it end. Each pair is found from
one cell and every block is sorted, so the arrays are the same for any thread count.

Errors inside ``nogil`` code set a code and the offending flat index; the Python layer
raises with the node list and node named.
"""

from libc.string cimport memset
from libc.math cimport floor, sqrt, isfinite, INFINITY
from libc.stdint cimport int64_t, uint32_t, uint64_t, uint8_t

from spheral._kernels._neighbors_util cimport (
    now_seconds, morton_encode, morton_decode, radix_sort, support2, RADIX_SIZE, prefetch_w)
from spheral._kernels._neighbors_cells cimport (
    LEVEL_SHIFT, FLAG_ANISO, FLAG_GHOST, FLAG_INTERNAL, Scratch, scratch_get, scratch_free,
    scratch_bytes, Node, node_okey, node_flag, Cells, Probes, cell_at, Grid, make_grid, make_keys, cell_box,
    Sorted, sort_dense, sort_radix, BOX_FACTOR, LEV_BOX, LEV_HASH, MAX_LEVELS,
    W_R2F, W_E2F, W_FLF, W_KEYF, W_PERM, W_NODES, W_HS, W_E2S, W_CSTART, W_SCR, W_LST,
    W_BX, W_BY, W_BZ, W_BR2, W_BK, W_UX, W_UY, W_UZ, W_UR2, W_UK, W_TMP, W_ROWS, W_CHI,
    W_CROW, W_SPLIT, W_BOFF)
from spheral._kernels._neighbors_sink cimport (
    Sink, sink_reset, sink_free, sink_push, sink_new_chunk, sink_bucket_size, sink_finish_block)
from cython.parallel cimport prange, threadid

cdef extern from *:
    """
    #include <stdint.h>
    /* Candidates k < n of a node at (xa, ya, za) with squared support r2a whose squared
       distance d2 = dx*dx + dy*dy + dz*dz (summed in that order) satisfies
       d2 <= max(R2[k], r2a), written ascending to out (room for n entries); returns
       their number. It is the same comparison, on the same rounded numbers, as the
       scalar form d2 - max(R2[k], r2a) <= 0 (with gradual underflow, fl(a - b) <= 0
       exactly when a <= b), so the accepted set does not depend on the path. With SSE2
       (part of x86-64) four candidates are scored two by two and compacted at once from
       their comparison masks: no branch depends on the data and the running count
       advances once per four candidates, where a separate score loop and a compaction
       loop cost a store, a reload and a dependent add per candidate. */
    #if defined(__SSE2__) && (defined(__x86_64__) || defined(_M_X64))
    #include <emmintrin.h>
    /* SPH_SELECT4: with the comparison masks of candidates k, k+1 (lo) and k+2, k+3
       (hi), store the accepted ones among them at out[m ...] through a table of their
       offsets (sph_sel_lut[mask]: accepted offsets first, padded with 3), two 16-byte
       stores, and advance m by their number. */
    static const int64_t sph_sel_lut[16][4] __attribute__((aligned(32))) = {
        {3,3,3,3},{0,3,3,3},{1,3,3,3},{0,1,3,3},{2,3,3,3},{0,2,3,3},{1,2,3,3},{0,1,2,3},
        {3,3,3,3},{0,3,3,3},{1,3,3,3},{0,1,3,3},{2,3,3,3},{0,2,3,3},{1,2,3,3},{0,1,2,3}};
    static const int sph_sel_cnt[16] = {0,1,1,2,1,2,2,3,1,2,2,3,2,3,3,4};
    #define SPH_SELECT4(LO, HI)                                                        \
        {                                                                              \
            int msk = (LO) | ((HI) << 2);                                              \
            const __m128i kk = _mm_set1_epi64x(k);                                     \
            const __m128i* t = (const __m128i*)sph_sel_lut[msk];                       \
            _mm_storeu_si128((__m128i*)(out + m), _mm_add_epi64(kk, _mm_load_si128(t)));    \
            _mm_storeu_si128((__m128i*)(out + m + 2),                                  \
                             _mm_add_epi64(kk, _mm_load_si128(t + 1)));                \
            m += sph_sel_cnt[msk];                                                     \
        }
    #define SPH_MASK(D2, RR) _mm_movemask_pd(_mm_cmple_pd((D2), _mm_max_pd((RR), va)))
    static inline int64_t sph_select3(const double* X, const double* Y, const double* Z,
                                      const double* R2, int64_t n, double xa, double ya,
                                      double za, double r2a, int64_t* out) {
        const __m128d vx = _mm_set1_pd(xa), vy = _mm_set1_pd(ya), vz = _mm_set1_pd(za);
        const __m128d va = _mm_set1_pd(r2a);
        int64_t k = 0, m = 0;
        for (; k + 3 < n; k += 4) {
            __m128d dx = _mm_sub_pd(vx, _mm_loadu_pd(X + k));
            __m128d dy = _mm_sub_pd(vy, _mm_loadu_pd(Y + k));
            __m128d dz = _mm_sub_pd(vz, _mm_loadu_pd(Z + k));
            __m128d ex = _mm_sub_pd(vx, _mm_loadu_pd(X + k + 2));
            __m128d ey = _mm_sub_pd(vy, _mm_loadu_pd(Y + k + 2));
            __m128d ez = _mm_sub_pd(vz, _mm_loadu_pd(Z + k + 2));
            __m128d d2 = _mm_add_pd(_mm_add_pd(_mm_mul_pd(dx, dx), _mm_mul_pd(dy, dy)),
                                    _mm_mul_pd(dz, dz));
            __m128d e2 = _mm_add_pd(_mm_add_pd(_mm_mul_pd(ex, ex), _mm_mul_pd(ey, ey)),
                                    _mm_mul_pd(ez, ez));
            SPH_SELECT4(SPH_MASK(d2, _mm_loadu_pd(R2 + k)), SPH_MASK(e2, _mm_loadu_pd(R2 + k + 2)))
        }
        for (; k < n; k++) {
            double dx = xa - X[k], dy = ya - Y[k], dz = za - Z[k], rb = R2[k];
            out[m] = k;
            m += dx * dx + dy * dy + dz * dz <= (rb > r2a ? rb : r2a);
        }
        return m;
    }
    static inline int64_t sph_select2(const double* X, const double* Y, const double* R2,
                                      int64_t n, double xa, double ya, double r2a,
                                      int64_t* out) {
        const __m128d vx = _mm_set1_pd(xa), vy = _mm_set1_pd(ya);
        const __m128d va = _mm_set1_pd(r2a);
        int64_t k = 0, m = 0;
        for (; k + 3 < n; k += 4) {
            __m128d dx = _mm_sub_pd(vx, _mm_loadu_pd(X + k));
            __m128d dy = _mm_sub_pd(vy, _mm_loadu_pd(Y + k));
            __m128d ex = _mm_sub_pd(vx, _mm_loadu_pd(X + k + 2));
            __m128d ey = _mm_sub_pd(vy, _mm_loadu_pd(Y + k + 2));
            __m128d d2 = _mm_add_pd(_mm_mul_pd(dx, dx), _mm_mul_pd(dy, dy));
            __m128d e2 = _mm_add_pd(_mm_mul_pd(ex, ex), _mm_mul_pd(ey, ey));
            SPH_SELECT4(SPH_MASK(d2, _mm_loadu_pd(R2 + k)), SPH_MASK(e2, _mm_loadu_pd(R2 + k + 2)))
        }
        for (; k < n; k++) {
            double dx = xa - X[k], dy = ya - Y[k], rb = R2[k];
            out[m] = k;
            m += dx * dx + dy * dy <= (rb > r2a ? rb : r2a);
        }
        return m;
    }

    /* The same selection eight candidates at a time in 256-bit registers, for x86-64
       processors with AVX2, compiled for that target alone and chosen at run time
       (sph_pick_select), so the extension still runs on any x86-64. Only AVX2 is enabled,
       not FMA: every product and sum is rounded as in the SSE2 and scalar forms. */
    #if defined(__GNUC__) && !defined(SPH_NO_AVX2)
    #include <immintrin.h>
    #define SPH_HAVE_AVX2_PATH 1
    #define SPH_MASK4(D2, RR) _mm256_movemask_pd(_mm256_cmp_pd((D2), _mm256_max_pd((RR), va), _CMP_LE_OQ))
    #define SPH_SELECT4_AVX(MSK, K0)                                                   \
        {                                                                              \
            int msk_ = (MSK);                                                          \
            _mm256_storeu_si256((__m256i*)(out + m),                                   \
                _mm256_add_epi64(_mm256_set1_epi64x(K0),                               \
                                 _mm256_load_si256((const __m256i*)sph_sel_lut[msk_])));  \
            m += sph_sel_cnt[msk_];                                                    \
        }
    __attribute__((target("avx2")))
    static int64_t sph_select3_avx2(const double* X, const double* Y, const double* Z,
                                    const double* R2, int64_t n, double xa, double ya,
                                    double za, double r2a, int64_t* out) {
        const __m256d vx = _mm256_set1_pd(xa), vy = _mm256_set1_pd(ya), vz = _mm256_set1_pd(za);
        const __m256d va = _mm256_set1_pd(r2a);
        int64_t k = 0, m = 0;
        for (; k + 7 < n; k += 8) {
            __m256d dx = _mm256_sub_pd(vx, _mm256_loadu_pd(X + k));
            __m256d dy = _mm256_sub_pd(vy, _mm256_loadu_pd(Y + k));
            __m256d dz = _mm256_sub_pd(vz, _mm256_loadu_pd(Z + k));
            __m256d ex = _mm256_sub_pd(vx, _mm256_loadu_pd(X + k + 4));
            __m256d ey = _mm256_sub_pd(vy, _mm256_loadu_pd(Y + k + 4));
            __m256d ez = _mm256_sub_pd(vz, _mm256_loadu_pd(Z + k + 4));
            __m256d d2 = _mm256_add_pd(_mm256_add_pd(_mm256_mul_pd(dx, dx), _mm256_mul_pd(dy, dy)),
                                       _mm256_mul_pd(dz, dz));
            __m256d e2 = _mm256_add_pd(_mm256_add_pd(_mm256_mul_pd(ex, ex), _mm256_mul_pd(ey, ey)),
                                       _mm256_mul_pd(ez, ez));
            int m1 = SPH_MASK4(d2, _mm256_loadu_pd(R2 + k));
            int m2 = SPH_MASK4(e2, _mm256_loadu_pd(R2 + k + 4));
            SPH_SELECT4_AVX(m1, k)
            SPH_SELECT4_AVX(m2, k + 4)
        }
        if (k + 3 < n) {
            __m256d dx = _mm256_sub_pd(vx, _mm256_loadu_pd(X + k));
            __m256d dy = _mm256_sub_pd(vy, _mm256_loadu_pd(Y + k));
            __m256d dz = _mm256_sub_pd(vz, _mm256_loadu_pd(Z + k));
            __m256d d2 = _mm256_add_pd(_mm256_add_pd(_mm256_mul_pd(dx, dx), _mm256_mul_pd(dy, dy)),
                                       _mm256_mul_pd(dz, dz));
            SPH_SELECT4_AVX(SPH_MASK4(d2, _mm256_loadu_pd(R2 + k)), k)
            k += 4;
        }
        for (; k < n; k++) {
            double dx = xa - X[k], dy = ya - Y[k], dz = za - Z[k], rb = R2[k];
            out[m] = k;
            m += dx * dx + dy * dy + dz * dz <= (rb > r2a ? rb : r2a);
        }
        return m;
    }
    __attribute__((target("avx2")))
    static int64_t sph_select2_avx2(const double* X, const double* Y, const double* R2,
                                    int64_t n, double xa, double ya, double r2a,
                                    int64_t* out) {
        const __m256d vx = _mm256_set1_pd(xa), vy = _mm256_set1_pd(ya);
        const __m256d va = _mm256_set1_pd(r2a);
        int64_t k = 0, m = 0;
        for (; k + 7 < n; k += 8) {
            __m256d dx = _mm256_sub_pd(vx, _mm256_loadu_pd(X + k));
            __m256d dy = _mm256_sub_pd(vy, _mm256_loadu_pd(Y + k));
            __m256d ex = _mm256_sub_pd(vx, _mm256_loadu_pd(X + k + 4));
            __m256d ey = _mm256_sub_pd(vy, _mm256_loadu_pd(Y + k + 4));
            __m256d d2 = _mm256_add_pd(_mm256_mul_pd(dx, dx), _mm256_mul_pd(dy, dy));
            __m256d e2 = _mm256_add_pd(_mm256_mul_pd(ex, ex), _mm256_mul_pd(ey, ey));
            int m1 = SPH_MASK4(d2, _mm256_loadu_pd(R2 + k));
            int m2 = SPH_MASK4(e2, _mm256_loadu_pd(R2 + k + 4));
            SPH_SELECT4_AVX(m1, k)
            SPH_SELECT4_AVX(m2, k + 4)
        }
        if (k + 3 < n) {
            __m256d dx = _mm256_sub_pd(vx, _mm256_loadu_pd(X + k));
            __m256d dy = _mm256_sub_pd(vy, _mm256_loadu_pd(Y + k));
            __m256d d2 = _mm256_add_pd(_mm256_mul_pd(dx, dx), _mm256_mul_pd(dy, dy));
            SPH_SELECT4_AVX(SPH_MASK4(d2, _mm256_loadu_pd(R2 + k)), k)
            k += 4;
        }
        for (; k < n; k++) {
            double dx = xa - X[k], dy = ya - Y[k], rb = R2[k];
            out[m] = k;
            m += dx * dx + dy * dy <= (rb > r2a ? rb : r2a);
        }
        return m;
    }
    #endif
    #else
    static inline int64_t sph_select3(const double* X, const double* Y, const double* Z,
                                      const double* R2, int64_t n, double xa, double ya,
                                      double za, double r2a, int64_t* out) {
        int64_t k, m = 0;
        for (k = 0; k < n; k++) {
            double dx = xa - X[k], dy = ya - Y[k], dz = za - Z[k], rb = R2[k];
            out[m] = k;
            m += dx * dx + dy * dy + dz * dz <= (rb > r2a ? rb : r2a);
        }
        return m;
    }
    static inline int64_t sph_select2(const double* X, const double* Y, const double* R2,
                                      int64_t n, double xa, double ya, double r2a,
                                      int64_t* out) {
        int64_t k, m = 0;
        for (k = 0; k < n; k++) {
            double dx = xa - X[k], dy = ya - Y[k], rb = R2[k];
            out[m] = k;
            m += dx * dx + dy * dy <= (rb > r2a ? rb : r2a);
        }
        return m;
    }
    #endif
    typedef int64_t (*sph_select3_fn)(const double*, const double*, const double*,
                                      const double*, int64_t, double, double, double,
                                      double, int64_t*);
    typedef int64_t (*sph_select2_fn)(const double*, const double*, const double*, int64_t,
                                      double, double, double, int64_t*);
    /* The selection functions: AVX2 where the compiler built that path and the caller
       asks for it (use_avx2 != 0, which spheral._kernels._simd gives only when the
       processor and operating system support AVX2), else the baseline. Both accept
       exactly the same candidates. */
    static int sph_pick_select(int use_avx2, sph_select3_fn* f3, sph_select2_fn* f2) {
        *f3 = sph_select3;
        *f2 = sph_select2;
    #ifdef SPH_HAVE_AVX2_PATH
        if (use_avx2) {
            *f3 = sph_select3_avx2;
            *f2 = sph_select2_avx2;
            return 1;
        }
    #endif
        (void)use_avx2;
        return 0;
    }
    """
    # accepted candidates of one node in a neighbourhood (3D, 2D), see above
    int64_t select3 "sph_select3"(const double* X, const double* Y, const double* Z,
                                  const double* R2, int64_t n, double xa, double ya,
                                  double za, double r2a, int64_t* out) noexcept nogil
    int64_t select2 "sph_select2"(const double* X, const double* Y, const double* R2,
                                  int64_t n, double xa, double ya, double r2a,
                                  int64_t* out) noexcept nogil
    ctypedef int64_t (*select3_fn "sph_select3_fn")(const double*, const double*, const double*,
                                                    const double*, int64_t, double, double,
                                                    double, double, int64_t*) noexcept nogil
    ctypedef int64_t (*select2_fn "sph_select2_fn")(const double*, const double*, const double*,
                                                    int64_t, double, double, double,
                                                    int64_t*) noexcept nogil
    int pick_select "sph_pick_select"(int use_avx2, select3_fn* f3, select2_fn* f2) noexcept nogil


import threading

import numpy as np

from spheral._kernels import _simd
from spheral._kernels._neighbors_pool import pooled_empty, pooled_zeros, release_pool

cdef enum:
    # a block of owners collects about this many pairs (with its sort scratch, in L2)
    BLOCK_PAIRS = 1 << 15
    SINK_CHUNK = 1 << 12
    # bins of the upper layer of a cell's neighbourhood
    HOOD_BINS = 16
    # pair lists at least this long are written with streaming stores (beyond cache)
    STREAM_PAIRS = 1 << 18
    # most threads of one search, and the pieces of work each thread takes on average
    MAX_THREADS = 64
    CHUNKS_PER_THREAD = 8

# error codes, mirrored in spheral/neighbors/search.py
cdef enum:
    ERR_NONE = 0
    ERR_POSITION = 1
    ERR_H = 2
    ERR_MEMORY = 3
    ERR_TOO_MANY = 4

# Relative inflation of the bounding radius of an anisotropic H (the exact test follows).
cdef double ANISO_MARGIN = 1.0e-6
# Node-to-cell-box distances are compared with supports inflated by this factor: cell
# boxes are rebuilt from integer coordinates, which differs from the binning by rounding.
cdef double PRUNE_SLACK = 1.0 + 1.0e-5
# Relative inflation of a node's reach into the binned upper layer of its neighbourhood.
cdef double REACH_MARGIN = 1.0e-5

# Scratch memory and pair buckets kept between calls; a lock makes concurrent callers safe.
# The shared arrays (flat order, sorted nodes, cells) are in _scratch; each thread of a
# search has its own neighbourhood, candidates, pair sink and block-sort buffers.
cdef Scratch _scratch
cdef Scratch _tscratch[MAX_THREADS]
cdef Sink _tsink[MAX_THREADS]
_ws_lock = threading.Lock()

# Candidate selection of this processor (see sph_pick_select)
cdef select3_fn _select3
cdef select2_fn _select2
cdef int _simd_avx2 = pick_select(_simd.use_avx2(), &_select3, &_select2)


def select_simd(bint avx2=True):
    """Use the AVX2 candidate selection when ``avx2`` and the processor has it, else the
    SSE2 (x86-64 baseline) or scalar one; returns whether AVX2 is in use. Every path
    accepts exactly the same pairs. ``spheral._kernels._simd.select`` switches this and
    the pair passes together."""
    global _simd_avx2
    with _ws_lock:
        _simd_avx2 = pick_select(_simd.use_avx2(avx2), &_select3, &_select2)
    return bool(_simd_avx2)


def simd_in_use():
    """Whether the AVX2 candidate selection is in use."""
    return bool(_simd_avx2)


# Cell tables: BOX_FACTOR (default), 0 to hash every level of a radix-sorted grid, or -1
# to also hash a single level that would take the dense table (see cell_tables)
cdef int _box_factor = BOX_FACTOR


def cell_tables(int box_factor=BOX_FACTOR):
    """Choose the cell tables of later :func:`find_pairs` calls.

    Every choice finds the same pairs; this exists to test and measure the tables.

    Parameters
    ----------
    box_factor : int
        ``> 0``: a level gets a box table when the box of its occupied cells has at most
        ``box_factor`` times its cells (plus ``BOX_SLACK``), else a hashed one; the
        default is ``BOX_FACTOR`` (16). ``0``: every level of a radix-sorted grid is
        hashed. ``-1`` (or less): even a single uniform level, which otherwise takes the
        dense Morton table, is radix-sorted and hashed.

    Returns
    -------
    int
        The previous choice.
    """
    global _box_factor
    with _ws_lock:
        prev = _box_factor
        _box_factor = box_factor if box_factor >= -1 else -1
    return prev


def release_workspace():
    """Free the scratch memory kept between calls of :func:`find_pairs` and the array pool."""
    with _ws_lock:
        scratch_free(&_scratch)
        for t in range(MAX_THREADS):
            scratch_free(&_tscratch[t])
            sink_free(&_tsink[t])
        release_pool()


def workspace_bytes():
    """Bytes of scratch memory kept between calls of :func:`find_pairs`."""
    cdef size_t total = scratch_bytes(&_scratch)
    cdef int t
    for t in range(MAX_THREADS):
        total += (scratch_bytes(&_tscratch[t]) + <size_t>_tsink[t].pool_cap * 4
                  + <size_t>_tsink[t].cnext_cap * 4 + <size_t>_tsink[t].bcap * 24)
    return total


# -------------------------------------------------------------------------------------
# Pair tests between two blocks of sorted nodes
# -------------------------------------------------------------------------------------

cdef struct Search:
    const Node* nd        # sorted nodes
    const double* Hs      # sorted H padded to 3x3 (when some node is anisotropic)
    const double* e2s     # sorted extent^2 (when some node is anisotropic)
    double* scratch       # candidate scores of the current node
    int64_t* lst          # its accepted candidates
    Sink* sink
    int dim
    int ghost_pairs
    int64_t N
    int64_t tests
    Probes probes         # cell-table lookups and the entries they read
    int err


cdef inline double _eta2(const double* H, double dx, double dy, double dz) noexcept nogil:
    cdef double e0 = H[0] * dx + H[1] * dy + H[2] * dz
    cdef double e1 = H[3] * dx + H[4] * dy + H[5] * dz
    cdef double e2 = H[6] * dx + H[7] * dy + H[8] * dz
    return e0 * e0 + e1 * e1 + e2 * e2


cdef inline double _box_dist2(double x, double y, double z, const double* blo,
                              const double* bhi) noexcept nogil:
    # squared distance from a point to an axis-aligned box (padded axes are 0 in both)
    cdef double d2 = 0.0, t
    t = blo[0] - x if blo[0] > x else (x - bhi[0] if x > bhi[0] else 0.0)
    d2 += t * t
    t = blo[1] - y if blo[1] > y else (y - bhi[1] if y > bhi[1] else 0.0)
    d2 += t * t
    t = blo[2] - z if blo[2] > z else (z - bhi[2] if z > bhi[2] else 0.0)
    return d2 + t * t


cdef inline int _emit(Search* S, int64_t ka, int64_t kb) noexcept nogil:
    # the owner is the smaller key; keys of ghosts carry +N
    cdef int64_t i = ka if ka < kb else kb
    cdef int64_t j = ka + kb - i
    if i >= S.N:
        i -= S.N
    if j >= S.N:
        j -= S.N
    if sink_push(S.sink, i, j):
        S.err = ERR_MEMORY
        return 1
    return 0


cdef int _block_general(Search* S, int64_t a0, int64_t a1, int64_t b0, int64_t b1, int same,
                        const double* blo, const double* bhi, double r2b_max) noexcept nogil:
    # Cell pair with an anisotropic node (possibly with ghost-ghost pairs): the exact test
    # |H r|^2 <= extent^2 behind the bounding radii, pair by pair; nodes of cell a farther
    # from cell b's box than either support are skipped
    cdef const Node* nd = S.nd
    cdef int64_t a, b, bs
    cdef double xa, ya, za, r2a, r2b, dx, dy, dz, r2
    cdef int ok, fa, fb
    for a in range(a0, a1):
        xa = nd[a].x
        ya = nd[a].y
        za = nd[a].z
        r2a = nd[a].r2
        fa = node_flag(nd[a].key)
        if (not same and _box_dist2(xa, ya, za, blo, bhi)
                > (r2a if r2a > r2b_max else r2b_max) * PRUNE_SLACK):
            continue
        bs = a + 1 if same else b0
        S.tests += b1 - bs
        for b in range(bs, b1):
            dx = xa - nd[b].x
            dy = ya - nd[b].y
            dz = za - nd[b].z
            r2 = dx * dx + dy * dy + dz * dz
            r2b = nd[b].r2
            if r2 > r2a and r2 > r2b:
                continue
            fb = node_flag(nd[b].key)
            if (fa & fb & FLAG_GHOST) and not S.ghost_pairs:
                continue
            ok = 0
            if r2 <= r2a:
                ok = (fa & FLAG_ANISO) == 0 or _eta2(S.Hs + 9 * a, dx, dy, dz) <= S.e2s[a]
            if not ok and r2 <= r2b:
                ok = (fb & FLAG_ANISO) == 0 or _eta2(S.Hs + 9 * b, dx, dy, dz) <= S.e2s[b]
            if ok and _emit(S, node_okey(nd[a].key), node_okey(nd[b].key)):
                return 1
    return 0


cdef struct Hood:
    # The nodes of one cell's fast-path neighbour cells, copied into one contiguous run:
    # the cell's own nodes first (when its own pairs take the fast path), then the other
    # neighbours, and in 3D last those of the upper layer of the forward stencil (oz = +1,
    # 9 of its 13 cells), ordered by bins of z above the cell's top face. A node at height
    # z reaches no upper-layer node above z + R, so its candidates end at the end of one
    # bin and stay one contiguous run. (In 2D the upper row is too small to pay for it.)
    double* X
    double* Y
    double* Z
    double* R2
    int64_t* okey
    int64_t n             # entries
    int64_t nflat         # entries before the binned upper layer
    double top            # the cell's top face (z), and bins per unit length
    double bscale
    double r2up           # largest squared support in the upper layer
    double reach          # largest support of the cell and its upper layer (inflated)
    int64_t bend[HOOD_BINS]   # end of each bin (absolute index)
    Hood* up              # staging area of the upper layer (unbinned)
    int ghosts_only_internal  # some cell came in with ghosts on both sides of the pair:
                              # the ghost nodes of the cell then pair with internal ones only


cdef inline void _hood_add(Hood* B, const Search* S, int64_t s, int64_t e) noexcept nogil:
    cdef int64_t p, n = B.n
    for p in range(s, e):
        B.X[n] = S.nd[p].x
        B.Y[n] = S.nd[p].y
        B.Z[n] = S.nd[p].z
        B.R2[n] = S.nd[p].r2
        B.okey[n] = node_okey(S.nd[p].key)
        n += 1
    B.n = n


cdef inline void _hood_add_near(Hood* B, const Search* S, int64_t s, int64_t e,
                                const double* alo, const double* ahi, double r2a) noexcept nogil:
    # nodes s .. e - 1 of a neighbour cell, keeping (without branching) only those that
    # can reach the centre cell's box [alo, ahi] or be reached from it (r2a: the centre
    # cell's largest squared support)
    cdef int64_t p, n = B.n
    cdef double r2, x, y, z
    for p in range(s, e):
        x = S.nd[p].x
        y = S.nd[p].y
        z = S.nd[p].z
        r2 = S.nd[p].r2
        B.X[n] = x
        B.Y[n] = y
        B.Z[n] = z
        B.R2[n] = r2
        B.okey[n] = node_okey(S.nd[p].key)
        n += _box_dist2(x, y, z, alo, ahi) <= (r2 if r2 > r2a else r2a) * PRUNE_SLACK
    B.n = n


cdef inline int64_t _hood_bin(const Hood* B, double v) noexcept nogil:
    # bin of a height v above the top face, clamped to the bins (rounding can put an
    # upper-layer node a hair below the face)
    cdef double t = (v - B.top) * B.bscale
    if t < 1.0:
        return 0
    if t >= <double>(HOOD_BINS - 1):
        return HOOD_BINS - 1
    return <int64_t>t


cdef inline void _hood_bin_upper(Hood* B, double r2cell) noexcept nogil:
    # move the staged upper-layer entries B.up behind B's entries, in bins of z above
    # B.top; r2cell is the cell's largest squared support
    cdef Hood* U = B.up
    cdef int64_t k, p, q, n = U.n
    cdef int64_t cnt[HOOD_BINS]
    B.nflat = B.n
    if n == 0:
        return
    B.reach = sqrt(r2cell if r2cell > B.r2up else B.r2up) * (1.0 + REACH_MARGIN)
    for k in range(HOOD_BINS):
        cnt[k] = 0
    for p in range(n):
        cnt[_hood_bin(B, U.Z[p])] += 1
    q = B.n
    for k in range(HOOD_BINS):
        q += cnt[k]
        B.bend[k] = q
        cnt[k] = q - cnt[k]
    for p in range(n):
        k = _hood_bin(B, U.Z[p])
        q = cnt[k]
        cnt[k] = q + 1
        B.X[q] = U.X[p]
        B.Y[q] = U.Y[p]
        B.Z[q] = U.Z[p]
        B.R2[q] = U.R2[p]
        B.okey[q] = U.okey[p]
    B.n += n


cdef int _hood_pairs(Search* S, const Hood* B, int64_t a0, int64_t a1, int own) noexcept nogil:
    # Isotropic nodes a0 .. a1 - 1 of one cell against its neighbourhood B, which starts
    # with the cell itself when ``own`` (each pair inside the cell is then taken once, with
    # the partner after the node). The pair test is r^2 <= max(R_a^2, R_b^2). Per node,
    # one loop computes r^2 - max(...) for all candidates (no branches, vectorisable over
    # the contiguous copies), a second compacts the accepted ones, a third hands each
    # pair to the sink with the owner chosen without branching: three loops per node
    # over the whole neighbourhood instead of three per cell pair.
    cdef const double* X = B.X
    cdef const double* Y = B.Y
    cdef const double* Z = B.Z
    cdef const double* R2 = B.R2
    cdef const int64_t* okey = B.okey
    cdef double* sc = S.scratch
    cdef int64_t* lst = S.lst
    cdef int64_t a, bs, nb, k, m, t, ka, kb, i, j, N = S.N, bk, w, hi
    cdef double xa, ya, za, r2a, rb, dx, dy, dz
    cdef int dim = S.dim, ghost_a
    cdef Sink* K = S.sink
    cdef uint32_t* pool = K.pool
    cdef int64_t* tail = K.tail
    cdef const int64_t* lim = K.lim
    cdef int shift = K.shift, jbits = K.jbits
    cdef int64_t lmask = K.lmask
    for a in range(a0, a1):
        xa = S.nd[a].x
        ya = S.nd[a].y
        za = S.nd[a].z
        r2a = S.nd[a].r2
        ka = node_okey(S.nd[a].key)
        ghost_a = B.ghosts_only_internal and ka >= N
        bs = a - a0 + 1 if own else 0
        # upper-layer nodes above the reach of every support involved cannot pair with a
        hi = B.bend[_hood_bin(B, za + B.reach)] if B.nflat < B.n else B.n
        nb = hi - bs
        if nb <= 0:
            continue
        S.tests += nb
        if dim == 3:
            m = _select3(X + bs, Y + bs, Z + bs, R2 + bs, nb, xa, ya, za, r2a, lst)
        elif dim == 2:
            m = _select2(X + bs, Y + bs, R2 + bs, nb, xa, ya, r2a, lst)
        else:
            for k in range(nb):
                dx = xa - X[bs + k]
                rb = R2[bs + k]
                sc[k] = dx * dx - (rb if rb > r2a else r2a)
            m = 0
            for k in range(nb):
                lst[m] = k
                m += sc[k] <= 0.0
        # sink_push with the sink's fields held in locals (stores to the pool could
        # otherwise alias them and force reloads every pair)
        if ghost_a:
            # a ghost node of a cell that came in with ghosts on both sides: keep its
            # internal partners only (ghost-ghost pairs are not wanted)
            k = 0
            for t in range(m):
                lst[k] = lst[t]
                k += okey[bs + lst[t]] < N
            m = k
        for t in range(m):
            kb = okey[bs + lst[t]]
            i = ka if ka < kb else kb
            j = ka + kb - i
            i = i - N if i >= N else i
            j = j - N if j >= N else j
            bk = i >> shift
            w = tail[bk]
            if w == lim[bk]:
                w = sink_new_chunk(K, bk)
                if w < 0:
                    S.err = ERR_MEMORY
                    return 1
                pool = K.pool
            pool[w] = <uint32_t>(((i & lmask) << jbits) | j)
            # a bucket's entries are written front to back into pool memory kept from
            # the last build, whose lines other work may have evicted: ask for the
            # line four ahead (64 entries) so its read is under way before it is hit
            prefetch_w(pool + w + 64)
            tail[bk] = w + 1
    return 0


cdef inline int _pair_fast(const Search* S, const Cells* C, int64_t ca, int64_t cb) noexcept nogil:
    # whether the pairs between cells ca and cb can take the isotropic fast path: 0 no
    # (an anisotropic node), 1 yes, 2 yes with the ghost-ghost pairs dropped at hand-off
    cdef int fa = C.flag[ca], fb = C.flag[cb]
    if (fa | fb) & FLAG_ANISO:
        return 0
    return 2 if (fa & fb & FLAG_GHOST) and not S.ghost_pairs else 1


cdef inline int _pair_none(const Search* S, const Cells* C, int64_t ca, int64_t cb) noexcept nogil:
    # whether cells ca and cb (or a cell with itself) cannot hold a wanted pair: both hold
    # ghosts only and ghost-ghost pairs are not wanted
    return not S.ghost_pairs and not ((C.flag[ca] | C.flag[cb]) & FLAG_INTERNAL)


cdef inline int _visit(Search* S, const Cells* C, Hood* B, int64_t ca, int64_t cb,
                       const double* alo, const double* ahi, const double* blo,
                       const double* bhi, int upper) noexcept nogil:
    # cell cb is a neighbour of ca: skip it when the cells are farther apart than any
    # support in them, add it to ca's neighbourhood (staged for binning when it is in
    # the upper layer), or search the pair in general
    cdef int q
    cdef double d2 = 0.0, t, m
    if S.err:
        return 1
    for q in range(3):
        t = blo[q] - ahi[q]
        if t < alo[q] - bhi[q]:
            t = alo[q] - bhi[q]
        if t > 0.0:
            d2 += t * t
    m = C.r2max[ca] if C.r2max[ca] > C.r2max[cb] else C.r2max[cb]
    if d2 > m * PRUNE_SLACK or _pair_none(S, C, ca, cb):
        return 0
    q = _pair_fast(S, C, ca, cb)
    if q:
        if q == 2:
            B.ghosts_only_internal = 1
        if upper:
            _hood_add_near(B.up, S, C.start[cb], C.start[cb + 1], alo, ahi, C.r2max[ca])
            if C.r2max[cb] > B.r2up:
                B.r2up = C.r2max[cb]
        else:
            _hood_add_near(B, S, C.start[cb], C.start[cb + 1], alo, ahi, C.r2max[ca])
        return 0
    return _block_general(S, C.start[ca], C.start[ca + 1], C.start[cb], C.start[cb + 1],
                          0, blo, bhi, C.r2max[cb])


# -------------------------------------------------------------------------------------
# The grid and the search
# -------------------------------------------------------------------------------------

cdef void _search(Search* S, Hood* B, const Grid* G, const Cells* C, const int64_t* occ,
                  const uint64_t* occ_key, int64_t k0, int64_t k1) noexcept nogil:
    # the pairs found from the occupied cells occ[k0:k1] (each pair is found from one cell)
    cdef int64_t k, c, q
    cdef int64_t cc[3]
    cdef int64_t nc[3]
    cdef int64_t pc[3]
    cdef double alo[3]
    cdef double ahi[3]
    cdef double blo[3]
    cdef double bhi[3]
    cdef int lev, L2, ox, oy, oz, own
    cdef int dim = G.dim
    cdef int hy = 1 if dim >= 2 else 0
    cdef int hz = 1 if dim >= 3 else 0
    cdef uint64_t key
    cdef Probes P
    P.lookups = 0
    P.reads = 0
    P.probes = 0
    for k in range(k0, k1):
        if S.err:
            break
        c = occ[k]
        key = occ_key[k]
        lev = <int>(key >> LEVEL_SHIFT)
        morton_decode(dim, key & (((<uint64_t>1) << LEVEL_SHIFT) - 1), cc)
        cell_box(G, lev, cc, alo, ahi)
        B.n = 0
        B.up.n = 0
        B.r2up = 0.0
        if dim == 3:
            B.top = ahi[2]
            B.bscale = HOOD_BINS * G.inv_s[lev]
        B.ghosts_only_internal = 0
        own = _pair_fast(S, C, c, c)
        if own:
            if own == 2:
                B.ghosts_only_internal = 1
            _hood_add(B, S, C.start[c], C.start[c + 1])
        elif not _pair_none(S, C, c, c) and _block_general(
                S, C.start[c], C.start[c + 1], C.start[c], C.start[c + 1], 1, alo, ahi,
                C.r2max[c]):
            break
        # forward half of the same-level stencil
        for oz in range(-hz, hz + 1):
            for oy in range(-hy, hy + 1):
                for ox in range(-1, 2):
                    if not (oz > 0 or (oz == 0 and (oy > 0 or (oy == 0 and ox > 0)))):
                        continue
                    nc[0] = cc[0] + ox
                    nc[1] = cc[1] + oy
                    nc[2] = cc[2] + oz
                    if nc[0] < 0 or nc[1] < 0 or nc[2] < 0:
                        continue
                    q = cell_at(C, lev, nc, dim, &P)
                    if q >= 0:
                        cell_box(G, lev, nc, blo, bhi)
                        _visit(S, C, B, c, q, alo, ahi, blo, bhi, oz > 0)
        # full stencil around the parent cell on every coarser non-empty level
        for L2 in range(lev + 1, G.nlev):
            if G.lev_count[L2] == 0:
                continue
            pc[0] = cc[0] >> (L2 - lev)
            pc[1] = cc[1] >> (L2 - lev)
            pc[2] = cc[2] >> (L2 - lev)
            for oz in range(-hz, hz + 1):
                for oy in range(-hy, hy + 1):
                    for ox in range(-1, 2):
                        nc[0] = pc[0] + ox
                        nc[1] = pc[1] + oy
                        nc[2] = pc[2] + oz
                        if nc[0] < 0 or nc[1] < 0 or nc[2] < 0:
                            continue
                        q = cell_at(C, L2, nc, dim, &P)
                        if q >= 0:
                            cell_box(G, L2, nc, blo, bhi)
                            _visit(S, C, B, c, q, alo, ahi, blo, bhi, 0)
        _hood_bin_upper(B, C.r2max[c])
        if S.err == ERR_NONE and B.n > 0:
            _hood_pairs(S, B, C.start[c], C.start[c + 1], own)
    S.probes.lookups += P.lookups
    S.probes.reads += P.reads
    S.probes.probes += P.probes


cdef int _sweep_1d(Search* S, const Cells* C, const int64_t* occ, int64_t ncell, int64_t k0,
                   int64_t k1) noexcept nogil:
    # 1D dense grid, every pair on the fast path: the forward neighbour of cell m is cell
    # m + 1, which follows it in sorted order, so the candidates of a node are the one run
    # of records after it up to the end of the next cell. No neighbourhood copies, no
    # lookups; otherwise the same three loops as _hood_pairs. Cells occ[k0:k1] of ncell.
    cdef const Node* nd = S.nd
    cdef double* sc = S.scratch
    cdef int64_t* lst = S.lst
    cdef int64_t k, c, a, b, e, hi, nb, m, t, ka, kb, i, j, N = S.N, bk, w
    cdef double xa, r2a, rb, dx
    cdef Sink* K = S.sink
    cdef uint32_t* pool = K.pool
    cdef int64_t* tail = K.tail
    cdef const int64_t* lim = K.lim
    cdef int shift = K.shift, jbits = K.jbits
    cdef int64_t lmask = K.lmask
    if S.err:
        return 1
    for k in range(k0, k1):
        c = occ[k]
        e = C.start[c + 1]
        hi = C.start[c + 2] if k + 1 < ncell and occ[k + 1] == c + 1 else e
        for a in range(C.start[c], e):
            xa = nd[a].x
            r2a = nd[a].r2
            ka = node_okey(nd[a].key)
            nb = hi - a - 1
            S.tests += nb
            for t in range(nb):
                b = a + 1 + t
                dx = xa - nd[b].x
                rb = nd[b].r2
                sc[t] = dx * dx - (rb if rb > r2a else r2a)
            m = 0
            for t in range(nb):
                lst[m] = a + 1 + t
                m += sc[t] <= 0.0
            for t in range(m):
                kb = node_okey(nd[lst[t]].key)
                i = ka if ka < kb else kb
                j = ka + kb - i
                i = i - N if i >= N else i
                j = j - N if j >= N else j
                bk = i >> shift
                w = tail[bk]
                if w == lim[bk]:
                    w = sink_new_chunk(K, bk)
                    if w < 0:
                        S.err = ERR_MEMORY
                        return 1
                    pool = K.pool
                pool[w] = <uint32_t>(((i & lmask) << jbits) | j)
                prefetch_w(pool + w + 64)
                tail[bk] = w + 1
    return 0


# -------------------------------------------------------------------------------------
# Entry point
# -------------------------------------------------------------------------------------

def find_pairs(const double[:, ::1] x, const double[:, ::1] H, const int64_t[::1] offsets,
               const int64_t[::1] n_internal, const double[::1] extent, bint ghost_pairs,
               int nthreads=1, int64_t pairs_per_thread=8192):
    """Unique interacting pairs over a flat node set; see the module docstring.

    The search and the block sort run on up to ``nthreads`` threads (OpenMP, where the
    build has it), at most one per ``pairs_per_thread`` estimated pairs. Every thread
    count gives the same arrays: each pair is found from one cell whichever thread takes
    it, and every block of owners is sorted.

    Returns ``(err, where, pi, pj, row_ptr, info)``. ``err`` is 0 on success, otherwise an
    error code (1 non-finite position, 2 unusable H, 3 out of memory, 4 too many nodes)
    with ``where`` the flat index at fault (or -1). ``pi``/``pj`` are the sorted pairs,
    ``row_ptr`` (N+1) the start of each node's pairs as ``i``, ``info`` search statistics:
    ``levels``, ``cells``, ``tests`` (candidate pairs scored), ``pairs``, ``anisotropic``,
    ``dense_cells`` (the one Morton-indexed table), ``box_levels`` / ``hashed_levels``
    (per-level tables otherwise), ``lookups``, ``table_reads`` and ``probes`` (cell
    lookups, those inside their level's box, table entries read), ``pair_blocks``,
    ``pool_growths``, ``threads`` (the threads the work was cut for; a build without
    OpenMP runs their shares one after the other) and ``seconds`` by phase (wall time).
    """
    with _ws_lock:
        return _find_pairs(x, H, offsets, n_internal, extent, ghost_pairs, nthreads,
                           pairs_per_thread)


cdef void _search_cells(Search* S, Hood* B, const Grid* G, const Cells* C, const Sorted* T,
                        int one_d, int64_t k0, int64_t k1) noexcept nogil:
    # the pairs found from the occupied cells occ[k0:k1]: the 1D sweep or the grid search
    if one_d:
        _sweep_1d(S, C, T.occ, T.ncell, k0, k1)
    else:
        _search(S, B, G, C, T.occ, T.occ_key, k0, k1)


cdef void _split_cells(const Cells* C, const int64_t* occ, int64_t ncell, int64_t N,
                       int64_t nchunk, int64_t* bounds) noexcept nogil:
    # bounds[q]:bounds[q + 1] (q < nchunk) are runs of occupied cells holding about equal
    # numbers of nodes (records of a cell follow those of the cells before it)
    cdef int64_t k = 0, q
    bounds[0] = 0
    for q in range(1, nchunk):
        while k < ncell and C.start[occ[k]] < (N * q) // nchunk:
            k += 1
        bounds[q] = k
    bounds[nchunk] = ncell


cdef int _bit_length(uint64_t v) noexcept nogil:
    cdef int n = 0
    while v:
        n += 1
        v >>= 1
    return n


cdef int _supports(const double[:, ::1] x, const double[:, ::1] H, const int64_t[::1] offsets,
                   const int64_t[::1] n_internal, const double[::1] extent, Grid* G,
                   double* R2f, double* e2f, uint8_t* flf, double* r2range, int* kinds,
                   int64_t* where) noexcept nogil:
    # Flat order: validate, squared supports R2f, extents^2 e2f, flags flf; the bounding
    # box into G.lo / G.hi, the range of R2f into r2range, and into kinds
    # FLAG_ANISO | FLAG_GHOST when some node is anisotropic / a ghost. Returns an error
    # code with the node at fault in ``where``.
    cdef int64_t k, f, lo_k, hi_k
    cdef int q, dim = <int>x.shape[1]
    cdef double e2, v
    cdef uint8_t an
    for q in range(3):
        G.lo[q] = 0.0
        G.hi[q] = 0.0
    for q in range(dim):
        G.lo[q] = x[0, q]
        G.hi[q] = x[0, q]
    r2range[0] = INFINITY
    r2range[1] = 0.0
    kinds[0] = 0
    for k in range(extent.shape[0]):
        lo_k = offsets[k]
        hi_k = offsets[k + 1]
        e2 = extent[k] * extent[k]
        for f in range(lo_k, hi_k):
            for q in range(dim):
                v = x[f, q]
                if not isfinite(v):
                    where[0] = f
                    return ERR_POSITION
                G.lo[q] = v if v < G.lo[q] else G.lo[q]
                G.hi[q] = v if v > G.hi[q] else G.hi[q]
            if support2(&H[f, 0], dim, e2, &R2f[f], &an, ANISO_MARGIN):
                where[0] = f
                return ERR_H
            r2range[0] = R2f[f] if R2f[f] < r2range[0] else r2range[0]
            r2range[1] = R2f[f] if R2f[f] > r2range[1] else r2range[1]
            e2f[f] = e2
            flf[f] = (FLAG_GHOST if (f - lo_k) >= n_internal[k] else 0) | (FLAG_ANISO if an else 0)
            kinds[0] |= FLAG_ANISO if an else 0
        if n_internal[k] < hi_k - lo_k:
            kinds[0] |= FLAG_GHOST
    return ERR_NONE


cdef int _sort_nodes(const double[:, ::1] x, const double* R2f, const uint8_t* flf,
                     uint64_t* keys, int64_t N, int want_perm, Grid* G, Sorted* T,
                     Cells* C) noexcept nogil:
    # records in cell order and the cell tables (one dense table for one level whose
    # Morton codes span at most ~4N values, otherwise a box or hashed table per level);
    # 1 when out of memory
    cdef int64_t* st
    T.nd = <Node*>scratch_get(&_scratch, W_NODES, N, sizeof(Node))
    T.perm = <int64_t*>scratch_get(&_scratch, W_PERM, N, sizeof(int64_t))
    if T.nd == NULL or T.perm == NULL:
        return 1
    C.dense = G.nlev == 1 and G.span <= <uint64_t>(4 * N + 4096) and _box_factor >= 0
    if C.dense:
        C.span = G.span
        st = <int64_t*>scratch_get(&_scratch, W_CSTART, G.span + 2, sizeof(int64_t))
        if st == NULL:
            return 1
        memset(st, 0, (G.span + 2) * sizeof(int64_t))
        make_keys(G, x, R2f, N, keys, st)
        if sort_dense(&_scratch, T, G, x, R2f, flf, keys, st, N, want_perm):
            return 1
    else:
        make_keys(G, x, R2f, N, keys, NULL)
        if sort_radix(&_scratch, T, C, G, x, R2f, flf, keys, N,
                      _box_factor if _box_factor > 0 else 0):
            return 1
    C.start = T.start
    C.flag = T.cflag
    C.r2max = T.cr2
    return 0


cdef int _gather_aniso(const double[:, ::1] H, const double* e2f, const Sorted* T,
                       int64_t N, int dim, Search* S) noexcept nogil:
    # H (padded to 3x3) and extent^2 in sorted order, for the exact anisotropic test
    cdef int64_t p, f
    cdef int q, m
    cdef double* Hs = <double*>scratch_get(&_scratch, W_HS, 9 * N, sizeof(double))
    cdef double* e2s = <double*>scratch_get(&_scratch, W_E2S, N, sizeof(double))
    if Hs == NULL or e2s == NULL:
        return 1
    memset(Hs, 0, 9 * N * sizeof(double))
    for p in range(N):
        f = T.perm[p]
        e2s[p] = e2f[f]
        for q in range(dim):
            for m in range(dim):
                Hs[9 * p + 3 * q + m] = H[f, q * dim + m]
    S.Hs = Hs
    S.e2s = e2s
    return 0


cdef double _pairs_per_node(const Sorted* T, int64_t N, int dim) noexcept nogil:
    # estimated from the cell populations (half a ball over a cell's volume, times the
    # nodes in the cell)
    cdef double cd = 2.094 if dim == 3 else (1.571 if dim == 2 else 1.0)
    return cd * T.sum_n2 / <double>N + 0.5


cdef int _plan_sinks(const Sorted* T, int64_t N, int dim, int nsinks) noexcept nogil:
    # Owners go to blocks of 2^shift flat indices holding about BLOCK_PAIRS pairs, in
    # chunks of about a quarter of a block; an entry holds the owner's place in its block
    # and the partner in 32 bits. Each of the ``nsinks`` sinks (one per thread) has the
    # same blocks and room for its share of the estimated pairs; a pool grows if its
    # estimate is short.
    cdef double ppn = _pairs_per_node(T, N, dim)
    cdef int t
    cdef int jbits = _bit_length(<uint64_t>(N - 1)) if N > 1 else 1
    cdef int shift = 1
    cdef int64_t chunk = 256
    while shift < 32 - jbits and ((<int64_t>2) << shift) * ppn <= BLOCK_PAIRS:
        shift += 1
    while chunk < SINK_CHUNK and 8 * chunk <= ppn * ((<int64_t>1) << shift):
        chunk *= 2
    for t in range(nsinks):
        if sink_reset(&_tsink[t], N, shift, jbits, chunk, <int64_t>(ppn * N * 1.2) // nsinks):
            return 1
    return 0


cdef int _hood_buffers(Scratch* W, Hood* B, Hood* U, int64_t N) noexcept nogil:
    # a cell's neighbourhood and the staging area of its upper layer, each at most N
    # entries (the caller passes a tighter bound), in one thread's scratch W
    B.X = <double*>scratch_get(W, W_BX, N, sizeof(double))
    B.Y = <double*>scratch_get(W, W_BY, N, sizeof(double))
    B.Z = <double*>scratch_get(W, W_BZ, N, sizeof(double))
    B.R2 = <double*>scratch_get(W, W_BR2, N, sizeof(double))
    B.okey = <int64_t*>scratch_get(W, W_BK, N, sizeof(int64_t))
    U.X = <double*>scratch_get(W, W_UX, N, sizeof(double))
    U.Y = <double*>scratch_get(W, W_UY, N, sizeof(double))
    U.Z = <double*>scratch_get(W, W_UZ, N, sizeof(double))
    U.R2 = <double*>scratch_get(W, W_UR2, N, sizeof(double))
    U.okey = <int64_t*>scratch_get(W, W_UK, N, sizeof(int64_t))
    B.up = U
    B.nflat = 0
    return (B.X == NULL or B.Y == NULL or B.Z == NULL or B.R2 == NULL or B.okey == NULL
            or U.X == NULL or U.Y == NULL or U.Z == NULL or U.R2 == NULL or U.okey == NULL)


cdef _find_pairs(const double[:, ::1] x, const double[:, ::1] H, const int64_t[::1] offsets,
                 const int64_t[::1] n_internal, const double[::1] extent, bint ghost_pairs,
                 int nthreads, int64_t pairs_per_thread):
    cdef int64_t N = x.shape[0]
    cdef int dim = <int>x.shape[1]
    cdef int nlists = <int>extent.shape[0]
    cdef int64_t k, npairs = 0, maxb = 0, nb, cap, est, nchunk = 1, q
    cdef int64_t where = -1
    cdef int err = ERR_NONE, kinds = 0, nhi_bits = 0, nt = 1, t, one_d = 0, stream
    cdef int64_t* bounds = NULL
    cdef int64_t* boff = NULL
    cdef double r2range[2]
    cdef double tm[7]
    cdef double* R2f
    cdef double* e2f
    cdef uint8_t* flf
    cdef uint64_t* keys
    cdef Grid G
    cdef Sorted T
    cdef Cells C
    cdef Search S
    cdef Search Ws[MAX_THREADS]
    cdef Hood Bs[MAX_THREADS]
    cdef Hood Us[MAX_THREADS]
    cdef uint32_t* tmps[MAX_THREADS]
    cdef uint32_t* rowss[MAX_THREADS]
    cdef int64_t* chis[MAX_THREADS]
    cdef int64_t* crows[MAX_THREADS]

    if dim < 1 or dim > 3:
        raise ValueError("find_pairs: dim must be 1, 2 or 3")
    if H.shape[0] != N or H.shape[1] != dim * dim:
        raise ValueError("find_pairs: H must have shape (N, dim*dim)")
    if offsets.shape[0] != nlists + 1 or n_internal.shape[0] != nlists:
        raise ValueError("find_pairs: offsets/n_internal do not match extent")
    if nlists == 0 or offsets[0] != 0 or offsets[nlists] != N:
        raise ValueError("find_pairs: offsets must run from 0 to N")
    if N >= 2147483647:
        return ERR_TOO_MANY, -1, None, None, None, {}
    if N == 0:
        return (ERR_NONE, -1, pooled_empty(0, np.int64), pooled_empty(0, np.int64),
                pooled_zeros(1, np.int64), {"levels": 0, "cells": 0, "tests": 0, "pairs": 0,
                                            "anisotropic": False, "dense_cells": False,
                                            "box_levels": 0, "hashed_levels": 0,
                                            "lookups": 0, "table_reads": 0, "probes": 0,
                                            "pair_blocks": 0, "pool_growths": 0,
                                            "threads": 1, "seconds": {}})

    memset(&G, 0, sizeof(Grid))
    memset(&T, 0, sizeof(Sorted))
    memset(&C, 0, sizeof(Cells))
    memset(&S, 0, sizeof(Search))
    with nogil:
        tm[0] = now_seconds()
        R2f = <double*>scratch_get(&_scratch, W_R2F, N, sizeof(double))
        e2f = <double*>scratch_get(&_scratch, W_E2F, N, sizeof(double))
        flf = <uint8_t*>scratch_get(&_scratch, W_FLF, N, sizeof(uint8_t))
        keys = <uint64_t*>scratch_get(&_scratch, W_KEYF, N, sizeof(uint64_t))
        if R2f == NULL or e2f == NULL or flf == NULL or keys == NULL:
            err = ERR_MEMORY
        else:
            err = _supports(x, H, offsets, n_internal, extent, &G, R2f, e2f, flf, r2range,
                            &kinds, &where)
        tm[1] = now_seconds()
        if err == ERR_NONE:
            G.dim = dim
            make_grid(&G, r2range[0], r2range[1])
            if _sort_nodes(x, R2f, flf, keys, N, kinds & FLAG_ANISO, &G, &T, &C):
                err = ERR_MEMORY
        if err == ERR_NONE and (kinds & FLAG_ANISO) and _gather_aniso(H, e2f, &T, N, dim, &S):
            err = ERR_MEMORY
        tm[2] = now_seconds()
        if err == ERR_NONE:
            S.nd = T.nd
            S.dim = dim
            S.N = N
            S.ghost_pairs = ghost_pairs
            # threads: at most one per pairs_per_thread estimated pairs
            est = <int64_t>(_pairs_per_node(&T, N, dim) * N)
            nt = nthreads if nthreads < MAX_THREADS else MAX_THREADS
            if pairs_per_thread > 0 and est // pairs_per_thread < nt:
                nt = <int>(est // pairs_per_thread)
            nt = nt if nt > 1 else 1
            nchunk = nt * CHUNKS_PER_THREAD if nt > 1 else 1
            bounds = <int64_t*>scratch_get(&_scratch, W_SPLIT, nchunk + 1, sizeof(int64_t))
            # a neighbourhood holds at most the 3^d cells around a cell on each level, so
            # it (and the candidates of one node) fits in that many of the fullest cells
            cap = T.max_cell * G.nlev * (27 if dim == 3 else (9 if dim == 2 else 3))
            cap = (cap if cap < N else N) + 1
            if bounds == NULL or _plan_sinks(&T, N, dim, nt):
                err = ERR_MEMORY
            for t in range(nt):
                if err:
                    break
                Ws[t] = S
                Ws[t].sink = &_tsink[t]
                Ws[t].scratch = <double*>scratch_get(&_tscratch[t], W_SCR, cap, sizeof(double))
                Ws[t].lst = <int64_t*>scratch_get(&_tscratch[t], W_LST, cap + 4, sizeof(int64_t))
                if (Ws[t].scratch == NULL or Ws[t].lst == NULL
                        or _hood_buffers(&_tscratch[t], &Bs[t], &Us[t], cap)):
                    err = ERR_MEMORY
        tm[3] = now_seconds()
        if err == ERR_NONE:
            one_d = dim == 1 and C.dense and not (kinds & FLAG_ANISO) and (
                ghost_pairs or not (kinds & FLAG_GHOST))
            _split_cells(&C, T.occ, T.ncell, N, nchunk, bounds)
            if nt > 1:
                for q in prange(nchunk, num_threads=nt, schedule="dynamic", chunksize=1):
                    t = threadid()
                    _search_cells(&Ws[t], &Bs[t], &G, &C, &T, one_d, bounds[q], bounds[q + 1])
            else:
                _search_cells(&Ws[0], &Bs[0], &G, &C, &T, one_d, 0, T.ncell)
            for t in range(nt):
                err = Ws[t].err if err == ERR_NONE else err
                S.tests += Ws[t].tests
                S.probes.lookups += Ws[t].probes.lookups
                S.probes.reads += Ws[t].probes.reads
                S.probes.probes += Ws[t].probes.probes
        if err == ERR_NONE:
            # where each block's pairs start in the output
            boff = <int64_t*>scratch_get(&_scratch, W_BOFF, _tsink[0].nbucket + 1,
                                         sizeof(int64_t))
            if boff == NULL:
                err = ERR_MEMORY
            else:
                boff[0] = 0
                for k in range(_tsink[0].nbucket):
                    nb = 0
                    for t in range(nt):
                        nb += sink_bucket_size(&_tsink[t], k)
                    boff[k + 1] = boff[k] + nb
                    if nb > maxb:
                        maxb = nb
                npairs = boff[_tsink[0].nbucket]
        tm[4] = now_seconds()
    if err:
        return err, where, None, None, None, {}

    pi_a = pooled_empty(npairs, np.int64)
    pj_a = pooled_empty(npairs, np.int64)
    ptr_a = pooled_empty(N + 1, np.int64)
    cdef int64_t[::1] pi = pi_a
    cdef int64_t[::1] pj = pj_a
    cdef int64_t[::1] ptr = ptr_a
    cdef int64_t* ppi = &pi[0] if npairs > 0 else NULL
    cdef int64_t* ppj = &pj[0] if npairs > 0 else NULL
    cdef int64_t* pptr = &ptr[0]
    cdef int64_t nbucket = _tsink[0].nbucket
    with nogil:
        tm[5] = now_seconds()
        # top-bits pass: about 8 entries of a block per bin
        nhi_bits = 4 if _tsink[0].jbits > 4 else _tsink[0].jbits
        while (nhi_bits < 11 and nhi_bits < _tsink[0].jbits
               and (8 << nhi_bits) < npairs // nbucket):
            nhi_bits += 1
        for t in range(nt):
            tmps[t] = <uint32_t*>scratch_get(&_tscratch[t], W_TMP, maxb, sizeof(uint32_t))
            rowss[t] = <uint32_t*>scratch_get(&_tscratch[t], W_ROWS, maxb, sizeof(uint32_t))
            chis[t] = <int64_t*>scratch_get(&_tscratch[t], W_CHI, ((<int64_t>1) << nhi_bits) + 1,
                                            sizeof(int64_t))
            crows[t] = <int64_t*>scratch_get(&_tscratch[t], W_CROW, _tsink[0].lmask + 2,
                                             sizeof(int64_t))
            if tmps[t] == NULL or rowss[t] == NULL or chis[t] == NULL or crows[t] == NULL:
                err = ERR_MEMORY
        if err == ERR_NONE:
            stream = npairs >= STREAM_PAIRS
            pptr[0] = 0
            if nt > 1 and nbucket > 1:
                for k in prange(nbucket, num_threads=nt, schedule="dynamic", chunksize=1):
                    t = threadid()
                    sink_finish_block(_tsink, nt, k, N, nhi_bits, ppi, ppj, pptr, boff[k],
                                      tmps[t], rowss[t], chis[t], crows[t], stream)
            else:
                for k in range(nbucket):
                    sink_finish_block(_tsink, nt, k, N, nhi_bits, ppi, ppj, pptr, boff[k],
                                      tmps[0], rowss[0], chis[0], crows[0], stream)
        tm[6] = now_seconds()
    if err:
        return err, -1, None, None, None, {}
    cdef int nbox_lev = 0, nhash_lev = 0
    cdef int64_t growths = 0
    for t in range(nt):
        growths += _tsink[t].ngrow
    if not C.dense:
        for k in range(MAX_LEVELS):
            nbox_lev += C.lev[k].kind == LEV_BOX
            nhash_lev += C.lev[k].kind == LEV_HASH
    info = {
        "levels": G.nlev, "cells": T.ncell, "tests": S.tests, "pairs": npairs,
        "anisotropic": bool(kinds & FLAG_ANISO), "dense_cells": bool(C.dense),
        "box_levels": nbox_lev, "hashed_levels": nhash_lev,
        "lookups": S.probes.lookups, "table_reads": S.probes.reads,
        "probes": S.probes.probes,
        "pair_blocks": nbucket, "pool_growths": growths,
        "threads": nt,
        "seconds": {"supports": tm[1] - tm[0], "sort": tm[2] - tm[1], "setup": tm[3] - tm[2],
                    "search": tm[4] - tm[3], "finish": tm[6] - tm[5]},
    }
    return ERR_NONE, -1, pi_a, pj_a, ptr_a, info


def morton_argsort(const double[:, ::1] x, const double[::1] lo, const double[::1] hi):
    """Permutation ordering points along the Morton curve of the box [lo, hi].

    Returns ``(err, where, order)``: ``err`` is 1 with ``where`` the first row holding a
    non-finite coordinate. Points in the same finest cell keep their input order.
    """
    cdef int64_t N = x.shape[0]
    cdef int dim = <int>x.shape[1]
    cdef int bits = 21 if dim == 3 else (31 if dim == 2 else 62)
    cdef int64_t top = ((<int64_t>1) << bits) - 1
    cdef double sc[3]
    cdef int64_t f, where = -1
    cdef int64_t cc[3]
    cdef int q, in_tmp = 0, err = 0
    keys_a = np.empty(N, np.uint64)
    perm_a = np.empty(N, np.int64)
    tk_a = np.empty(N, np.uint64)
    tv_a = np.empty(N, np.int64)
    cnt_a = np.empty(RADIX_SIZE, np.int64)
    cdef uint64_t[::1] keys = keys_a
    cdef int64_t[::1] perm = perm_a
    cdef uint64_t[::1] tk = tk_a
    cdef int64_t[::1] tv = tv_a
    cdef int64_t[::1] cnt = cnt_a
    if N == 0:
        return 0, -1, perm_a
    with nogil:
        for q in range(3):
            sc[q] = 0.0
        for q in range(dim):
            sc[q] = (<double>top) / (hi[q] - lo[q]) if hi[q] > lo[q] else 0.0
        for f in range(N):
            cc[0] = 0
            cc[1] = 0
            cc[2] = 0
            for q in range(dim):
                if not isfinite(x[f, q]):
                    err = 1
                    break
                cc[q] = <int64_t>floor((x[f, q] - lo[q]) * sc[q])
                if cc[q] < 0:
                    cc[q] = 0
                if cc[q] > top:
                    cc[q] = top
            if err:
                where = f
                break
            keys[f] = morton_encode(dim, cc[0], cc[1], cc[2])
            perm[f] = f
        if not err:
            in_tmp = radix_sort(&keys[0], &perm[0], N, &tk[0], &tv[0], &cnt[0])
    if err:
        return err, where, None
    return 0, -1, (tv_a if in_tmp else perm_a)
