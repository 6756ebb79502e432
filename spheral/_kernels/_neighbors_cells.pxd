# Nodes sorted into the cells of the neighbour search (_neighbors.pyx).
#
# Layout
# ------
# A node's key is ``level << 58 | morton(cell coordinates on that level)``; sorted by
# key, the nodes run level by level along a Morton (Z-order) curve and every cell is a
# contiguous run of equal keys. Each sorted node is one 40-byte ``Node`` record
# (coordinates with unused axes zero, squared bounding support, owner key and flags), so
# placing a node costs one random write and reading a cell streams memory.
#
# Cell tables map a cell (level and integer coordinates) to its run of records:
#
# * one dense table (one level whose Morton codes span at most ~4N values, e.g. any
#   uniform h): the key pass counts the codes, a counting sort writes every record
#   straight to its place, and the prefix-sum array itself is the table (cell m = nodes
#   start[m] .. start[m + 1] - 1);
# * otherwise an LSD radix sort of the keys and a gather of the records, then one table
#   per level (``Level``), chosen by how densely the level's cells fill the bounding box
#   of its occupied cells:
#   - a *box* table, when the box holds at most BOX_FACTOR times the level's cells (plus
#     BOX_SLACK): a row-major int32 array over the box, -1 for an empty cell. One load
#     answers every lookup, empty or not, and a lookup outside the box costs three
#     compares. Levels of a smoothly varying h are slabs of the domain, so this is the
#     usual case;
#   - a *hashed* table otherwise (sparse levels, e.g. clustered nodes): open addressing
#     with linear probing at load factor at most 1/2, the slot taken from the high bits
#     of the full key (level included) times 2^64 / phi (Fibonacci hashing). Scrambling
#     matters: the occupied cells of a level are runs of consecutive Morton codes, and a
#     slot taken from the key's low bits turns them into solid runs of occupied slots
#     that every lookup of an empty cell probes to the end (O(run length) per lookup).
#     With the scrambled slot a lookup probes about 1.5 slots (found) or 2.5 (empty) on
#     average (Knuth, TAOCP vol. 3, sec. 6.4, linear probing at load 1/2), and lookups
#     outside the level's box are answered before any probing.
#   Lookups are counted (``Probes``): all of them, those that read a table (inside the
#   level's box) and the table entries read, reported by the search as ``lookups``,
#   ``table_reads`` and ``probes``.
#
# Scratch buffers are kept between calls in a ``Scratch`` owned by the module, so that
# rebuilding every step reuses memory the operating system has already mapped.

from libc.stdlib cimport malloc, free
from libc.string cimport memset
from libc.math cimport floor, sqrt, ldexp, log2
from libc.stdint cimport int64_t, int32_t, uint64_t, uint8_t

from spheral._kernels._neighbors_util cimport (
    morton_encode, morton_decode, radix_sort, prefetch_w, hint_huge_pages, RADIX_SIZE)

cdef extern from *:
    """
    #define SPH_HASH_EMPTY 0xffffffffffffffffULL
    """
    uint64_t HASH_EMPTY "SPH_HASH_EMPTY"

cdef enum:
    HUGE_HINT_BYTES = 1 << 22   # scratch at least this large asks for 2 MB pages
    LEVEL_SHIFT = 58
    MAX_LEVELS = 24
    FLAG_ANISO = 1
    FLAG_GHOST = 2
    FLAG_INTERNAL = 4     # cell flags only: the cell holds an internal node
    FLAG_SHIFT = 56       # flags sit above the owner key in Node.key
    # a level gets a box table when its occupied box has at most
    # BOX_FACTOR * (its cells) + BOX_SLACK cells (4 bytes each)
    BOX_FACTOR = 16
    BOX_SLACK = 1024
    # kinds of per-level table
    LEV_EMPTY = 0
    LEV_BOX = 1
    LEV_HASH = 2


# -------------------------------------------------------------------------------------
# Scratch memory kept between calls
# -------------------------------------------------------------------------------------

# Buffers by role: flat-order arrays, sorted nodes, cell tables, the split of the cells
# between threads and the blocks' output offsets, then the search's neighbourhoods and the
# block sort of _neighbors_sink.pxd (those last ones once per thread).
cdef enum:
    W_R2F, W_E2F, W_FLF, W_KEYF, W_PERM, W_TK, W_TV, W_CNT,
    W_NODES, W_HS, W_E2S,
    W_CSTART, W_CFLAG, W_CR2, W_OCC, W_OKEYC, W_HK, W_BOXT,
    W_SPLIT, W_BOFF,
    W_SCR, W_LST, W_BX, W_BY, W_BZ, W_BR2, W_BK, W_UX, W_UY, W_UZ, W_UR2, W_UK,
    W_TMP, W_ROWS, W_CHI, W_CROW,
    W_COUNT


cdef struct Scratch:
    void* ptr[W_COUNT]
    size_t cap[W_COUNT]


cdef inline void* scratch_get(Scratch* W, int slot, int64_t n, size_t itemsize) noexcept nogil:
    """Buffer ``slot`` with room for ``n`` items (contents undefined), NULL if out of memory."""
    cdef size_t need = <size_t>(n if n > 0 else 1) * itemsize
    if need > W.cap[slot]:
        free(W.ptr[slot])
        need += need // 8 + 64
        W.ptr[slot] = malloc(need)
        W.cap[slot] = need if W.ptr[slot] != NULL else 0
        if W.ptr[slot] != NULL and need >= HUGE_HINT_BYTES:
            hint_huge_pages(W.ptr[slot], need)
    return W.ptr[slot]


cdef inline void scratch_free(Scratch* W) noexcept nogil:
    cdef int k
    for k in range(W_COUNT):
        free(W.ptr[k])
        W.ptr[k] = NULL
        W.cap[k] = 0


cdef inline size_t scratch_bytes(const Scratch* W) noexcept nogil:
    cdef size_t total = 0
    cdef int k
    for k in range(W_COUNT):
        total += W.cap[k]
    return total


# -------------------------------------------------------------------------------------
# Sorted nodes
# -------------------------------------------------------------------------------------

cdef struct Node:
    # one node in sorted order (unused axes are zero)
    double x
    double y
    double z
    double r2             # squared bounding support
    int64_t key           # owner key (flat index, plus N for ghosts) | flags << FLAG_SHIFT


cdef inline int64_t node_okey(int64_t key) noexcept nogil:
    return key & ((<int64_t>1 << FLAG_SHIFT) - 1)


cdef inline int node_flag(int64_t key) noexcept nogil:
    return <int>(key >> FLAG_SHIFT)


# -------------------------------------------------------------------------------------
# Cell tables
# -------------------------------------------------------------------------------------

cdef struct Level:
    # cell table of one level (multi-level grid, or one sparse level)
    int kind               # LEV_EMPTY, LEV_BOX or LEV_HASH
    int64_t lo[3]          # box of the occupied cells: coordinates lo .. lo + n - 1
    uint64_t n[3]          # (unused axes: lo 0, n 1)
    const int32_t* box     # LEV_BOX: cell of (lo + d) at box[d0 + n0 (d1 + n1 d2)], or -1


cdef struct HSlot:
    uint64_t key           # full key, or HASH_EMPTY
    int64_t cell


cdef struct Cells:
    const int64_t* start   # cell c holds sorted nodes start[c] .. start[c + 1] - 1
    const uint8_t* flag    # union of its nodes' flags
    const double* r2max    # largest squared support in the cell
    int dense              # one table by Morton code (cell = code) instead of per level
    uint64_t span          # dense: codes are below span
    Level lev[MAX_LEVELS]
    const HSlot* hslot     # hashed levels: open addressing, linear probing
    uint64_t hmask
    int hshift


cdef struct Probes:
    int64_t lookups
    int64_t reads          # lookups that read the table (inside the level's box)
    int64_t probes         # table entries read


cdef inline uint64_t hash_slot(uint64_t key, int shift) noexcept nogil:
    # Fibonacci hashing: the high bits of key * 2^64 / phi (Knuth, TAOCP vol. 3, 6.4)
    return (key * <uint64_t>0x9E3779B97F4A7C15) >> shift


cdef inline int64_t cell_at(const Cells* C, int lev, const int64_t* c, int dim,
                            Probes* P) noexcept nogil:
    """Cell at integer coordinates ``c`` (non-negative) on level ``lev``, or -1 when no
    node is there."""
    cdef uint64_t m, slot, k, key
    cdef uint64_t d0, d1, d2
    cdef const Level* L
    P.lookups += 1
    if C.dense:
        P.reads += 1
        P.probes += 1
        m = morton_encode(dim, c[0], c[1], c[2])
        if m >= C.span or C.start[m + 1] == C.start[m]:
            return -1
        return <int64_t>m
    L = &C.lev[lev]
    if L.kind == LEV_EMPTY:
        return -1
    d0 = <uint64_t>(c[0] - L.lo[0])
    d1 = <uint64_t>(c[1] - L.lo[1])
    d2 = <uint64_t>(c[2] - L.lo[2])
    if d0 >= L.n[0] or d1 >= L.n[1] or d2 >= L.n[2]:
        return -1
    P.reads += 1
    P.probes += 1
    if L.kind == LEV_BOX:
        return L.box[d0 + L.n[0] * (d1 + L.n[1] * d2)]
    key = ((<uint64_t>lev) << LEVEL_SHIFT) | morton_encode(dim, c[0], c[1], c[2])
    slot = hash_slot(key, C.hshift)
    while True:
        k = C.hslot[slot].key
        if k == key:
            return C.hslot[slot].cell
        if k == HASH_EMPTY:
            return -1
        slot = (slot + 1) & C.hmask
        P.probes += 1


# -------------------------------------------------------------------------------------
# The multi-level grid
# -------------------------------------------------------------------------------------

cdef inline double support_margin() noexcept nogil:
    # Relative inflation of supports before they are compared with cell sides; it covers
    # the rounding of cell coordinates (below 2^30 cells per axis, eps * 2^30 < 3e-7) and
    # of r_ij.
    return 4.0e-6


cdef inline int coord_bits(int dim) noexcept nogil:
    # bits per axis: Morton codes stay below bit 58 (the level), and cell coordinates below
    # 2^30 keep their rounding far under support_margin()
    if dim == 3:
        return 19
    elif dim == 2:
        return 28
    return 30


cdef struct Grid:
    int dim
    int nlev
    int64_t cmax
    double lo[3]
    double hi[3]
    double sz[MAX_LEVELS]
    double sz2[MAX_LEVELS]     # sz squared: levels of squared supports without a root
    double inv_s[MAX_LEVELS]
    int64_t lev_count[MAX_LEVELS]
    double s_top
    uint64_t span          # one level: Morton codes are below span


cdef inline void make_grid(Grid* G, double r2min, double r2max) noexcept nogil:
    # levels from the bounding box [G.lo, G.hi] and the range of squared supports
    cdef double rmax, rmin, span = 0.0
    cdef int64_t nc[3]
    cdef int q, L
    rmax = sqrt(r2max) * (1.0 + support_margin())
    rmin = sqrt(r2min) * (1.0 + support_margin())
    for q in range(G.dim):
        if G.hi[q] - G.lo[q] > span:
            span = G.hi[q] - G.lo[q]
    G.cmax = ((<int64_t>1) << coord_bits(G.dim)) - 4
    G.s_top = rmax
    if span / G.s_top > <double>G.cmax:
        G.s_top = span / <double>G.cmax
    G.nlev = 1
    while (G.nlev < MAX_LEVELS and ldexp(G.s_top, -G.nlev) >= rmin
           and span / ldexp(G.s_top, -G.nlev) <= <double>G.cmax):
        G.nlev += 1
    for L in range(G.nlev):
        G.sz[L] = ldexp(G.s_top, L - (G.nlev - 1))
        G.sz2[L] = G.sz[L] * G.sz[L]
        G.inv_s[L] = 1.0 / G.sz[L]
        G.lev_count[L] = 0
    # Morton codes of one level grow with every coordinate: the far corner bounds them
    for q in range(3):
        nc[q] = 0
    for q in range(G.dim):
        nc[q] = <int64_t>floor((G.hi[q] - G.lo[q]) * G.inv_s[0])
        if nc[q] > G.cmax:
            nc[q] = G.cmax
    G.span = morton_encode(G.dim, nc[0], nc[1], nc[2]) + 1


cdef inline void make_keys(Grid* G, const double[:, ::1] x, const double* R2, int64_t N,
                           uint64_t* keys, int64_t* hist) noexcept nogil:
    # key of every node (flat order); with ``hist`` (one level) also count the keys into
    # hist[key + 2]
    cdef int64_t f
    cdef int64_t cc[3]
    cdef int q, L
    cdef double rm, r2m, v, m2 = (1.0 + support_margin()) * (1.0 + support_margin())
    cdef uint64_t k
    for f in range(N):
        L = 0
        if 1 < G.nlev <= 6:
            # the lowest level whose cells hold the support: a few compares of squares
            # (the margin covers their rounding), no root or logarithm per node
            r2m = R2[f] * m2
            while L < G.nlev - 1 and r2m > G.sz2[L]:
                L += 1
        elif G.nlev > 1:
            rm = sqrt(R2[f]) * (1.0 + support_margin())
            L = G.nlev - 1 - <int>floor(log2(G.s_top / rm))
            if L < 0:
                L = 0
            if L > G.nlev - 1:
                L = G.nlev - 1
            while L < G.nlev - 1 and rm > G.sz[L]:
                L += 1
            while L > 0 and rm <= G.sz[L - 1]:
                L -= 1
        G.lev_count[L] += 1
        cc[0] = 0
        cc[1] = 0
        cc[2] = 0
        for q in range(G.dim):
            # floor, clamped to [0, cmax]: a truncating conversion once the value is
            # known to lie inside (floor is a library call on baseline x86-64)
            v = (x[f, q] - G.lo[q]) * G.inv_s[L]
            if v >= <double>G.cmax:
                cc[q] = G.cmax
            elif v > 0.0:
                cc[q] = <int64_t>v
            else:
                cc[q] = 0
        k = ((<uint64_t>L) << LEVEL_SHIFT) | morton_encode(G.dim, cc[0], cc[1], cc[2])
        keys[f] = k
        if hist != NULL:
            hist[k + 2] += 1


cdef inline void cell_box(const Grid* G, int lev, const int64_t* c, double* lo,
                          double* hi) noexcept nogil:
    # box of cell c (integer coordinates) on level lev; padded axes are 0
    cdef int q
    for q in range(3):
        if q < G.dim:
            lo[q] = G.lo[q] + c[q] * G.sz[lev]
            hi[q] = lo[q] + G.sz[lev]
        else:
            lo[q] = 0.0
            hi[q] = 0.0


# -------------------------------------------------------------------------------------
# Sorting the nodes into cells
# -------------------------------------------------------------------------------------

cdef struct Sorted:
    Node* nd
    int64_t* perm          # sorted position -> flat index (hashed table, or anisotropic)
    int64_t* start         # cell starts (dense: by Morton code; hashed: by cell)
    uint8_t* cflag
    double* cr2
    int64_t* occ           # occupied cells in Morton order ...
    uint64_t* occ_key      # ... and their keys
    int64_t ncell
    double sum_n2          # sum over cells of (nodes in the cell)^2
    int64_t max_cell       # nodes in the most populated cell


cdef inline void node_put(Node* n, const double[:, ::1] x, int dim, int64_t f, double r2,
                      uint8_t flag, int64_t N) noexcept nogil:
    n.x = x[f, 0]
    n.y = x[f, 1] if dim > 1 else 0.0
    n.z = x[f, 2] if dim > 2 else 0.0
    n.r2 = r2
    n.key = (f + (N if (flag & FLAG_GHOST) else 0)) | ((<int64_t>flag) << FLAG_SHIFT)


cdef inline void cell_summary(Sorted* T, int64_t c, int64_t s, int64_t e) noexcept nogil:
    cdef int64_t p
    cdef int fl = 0, nf
    cdef double r2 = 0.0
    for p in range(s, e):
        nf = node_flag(T.nd[p].key)
        fl |= nf | (0 if nf & FLAG_GHOST else FLAG_INTERNAL)
        if T.nd[p].r2 > r2:
            r2 = T.nd[p].r2
    T.cflag[c] = <uint8_t>fl
    T.cr2[c] = r2
    T.sum_n2 += <double>(e - s) * <double>(e - s)
    if e - s > T.max_cell:
        T.max_cell = e - s


cdef inline int sort_dense(Scratch* W, Sorted* T, const Grid* G, const double[:, ::1] x,
                           const double* R2f, const uint8_t* flf, const uint64_t* keys,
                           int64_t* st, int64_t N, int want_perm) noexcept nogil:
    # counting sort by Morton code (st[m + 2] holds the count of code m): every node's
    # record goes straight to its place, and st[m] .. st[m + 1] - 1 becomes the cell of m
    cdef int64_t span = <int64_t>G.span, f, m, p, n = 0
    T.cflag = <uint8_t*>scratch_get(W, W_CFLAG, span, sizeof(uint8_t))
    T.cr2 = <double*>scratch_get(W, W_CR2, span, sizeof(double))
    if T.cflag == NULL or T.cr2 == NULL:
        return 1
    for m in range(1, span + 2):
        n += st[m] > 0
        st[m] += st[m - 1]
    for f in range(N):
        # the records land in random order: start fetching the line of a record a few
        # nodes ahead (its cell's cursor may still move a little; a hint, not a need)
        if f + 16 < N:
            prefetch_w(T.nd + st[<int64_t>keys[f + 16] + 1])
        m = <int64_t>keys[f] + 1
        p = st[m]
        st[m] = p + 1
        node_put(T.nd + p, x, G.dim, f, R2f[f], flf[f], N)
        if want_perm:
            T.perm[p] = f
    T.start = st
    T.occ = <int64_t*>scratch_get(W, W_OCC, n, sizeof(int64_t))
    T.occ_key = <uint64_t*>scratch_get(W, W_OKEYC, n, sizeof(uint64_t))
    if T.occ == NULL or T.occ_key == NULL:
        return 1
    T.ncell = 0
    T.sum_n2 = 0.0
    for m in range(span):
        if st[m + 1] > st[m]:
            T.occ[T.ncell] = m
            T.occ_key[T.ncell] = <uint64_t>m
            T.ncell += 1
            cell_summary(T, m, st[m], st[m + 1])
    return 0


cdef inline int sort_radix(Scratch* W, Sorted* T, Cells* C, const Grid* G,
                           const double[:, ::1] x, const double* R2f, const uint8_t* flf,
                           uint64_t* keys, int64_t N, int box_factor) noexcept nogil:
    # radix sort of the keys, then a gather of the records; cells are runs of equal keys,
    # level by level; then the per-level tables (build_levels)
    cdef uint64_t* tk = <uint64_t*>scratch_get(W, W_TK, N, sizeof(uint64_t))
    cdef int64_t* tv = <int64_t*>scratch_get(W, W_TV, N, sizeof(int64_t))
    cdef int64_t* cnt = <int64_t*>scratch_get(W, W_CNT, RADIX_SIZE, sizeof(int64_t))
    cdef int64_t p, m, f
    if tk == NULL or tv == NULL or cnt == NULL:
        return 1
    for p in range(N):
        T.perm[p] = p
    if radix_sort(keys, T.perm, N, tk, tv, cnt):
        keys = tk
        T.perm = tv
    T.ncell = 0
    for p in range(N):
        f = T.perm[p]
        node_put(T.nd + p, x, G.dim, f, R2f[f], flf[f], N)
        if p == 0 or keys[p] != keys[p - 1]:
            T.ncell += 1
    T.start = <int64_t*>scratch_get(W, W_CSTART, T.ncell + 1, sizeof(int64_t))
    T.cflag = <uint8_t*>scratch_get(W, W_CFLAG, T.ncell, sizeof(uint8_t))
    T.cr2 = <double*>scratch_get(W, W_CR2, T.ncell, sizeof(double))
    T.occ = <int64_t*>scratch_get(W, W_OCC, T.ncell, sizeof(int64_t))
    T.occ_key = <uint64_t*>scratch_get(W, W_OKEYC, T.ncell, sizeof(uint64_t))
    if (T.start == NULL or T.cflag == NULL or T.cr2 == NULL or T.occ == NULL
            or T.occ_key == NULL):
        return 1
    m = -1
    for p in range(N):
        if p == 0 or keys[p] != keys[p - 1]:
            m += 1
            T.start[m] = p
            T.occ[m] = m
            T.occ_key[m] = keys[p]
    T.start[T.ncell] = N
    T.sum_n2 = 0.0
    for m in range(T.ncell):
        cell_summary(T, m, T.start[m], T.start[m + 1])
    return build_levels(W, T, C, G, box_factor)


cdef inline int build_levels(Scratch* W, const Sorted* T, Cells* C, const Grid* G,
                             int box_factor) noexcept nogil:
    # One table per level over the sorted cells (level-major, so each level's cells are
    # one run of T.occ_key): the box of its occupied cells, then a box table when that box
    # has at most box_factor * cells + BOX_SLACK entries (box_factor 0: always hashed),
    # otherwise slots in the shared hash table. 1 when out of memory.
    cdef int64_t m, m0, nbox = 0, nhash = 0, cap_h, off, slot
    cdef int64_t cc[3]
    cdef int64_t box_off[MAX_LEVELS]
    cdef int64_t hi[3]
    cdef uint64_t vol, kcode = ((<uint64_t>1) << LEVEL_SHIFT) - 1
    cdef int lev, q, dim = G.dim, bits = 4
    cdef Level* L
    cdef int32_t* box = NULL
    cdef HSlot* hs = NULL
    for lev in range(MAX_LEVELS):
        C.lev[lev].kind = LEV_EMPTY
        box_off[lev] = 0
    m = 0
    while m < T.ncell:
        lev = <int>(T.occ_key[m] >> LEVEL_SHIFT)
        L = &C.lev[lev]
        m0 = m
        for q in range(3):
            L.lo[q] = 0
            hi[q] = 0
        morton_decode(dim, T.occ_key[m] & kcode, cc)
        for q in range(dim):
            L.lo[q] = cc[q]
            hi[q] = cc[q]
        while m < T.ncell and <int>(T.occ_key[m] >> LEVEL_SHIFT) == lev:
            morton_decode(dim, T.occ_key[m] & kcode, cc)
            for q in range(dim):
                L.lo[q] = cc[q] if cc[q] < L.lo[q] else L.lo[q]
                hi[q] = cc[q] if cc[q] > hi[q] else hi[q]
            m += 1
        vol = 1
        for q in range(3):
            L.n[q] = <uint64_t>(hi[q] - L.lo[q] + 1)
            vol *= L.n[q]
        # vol < 2^58 (coordinates below 2^coord_bits); compare as doubles all the same
        if box_factor > 0 and <double>vol <= <double>box_factor * <double>(m - m0) + BOX_SLACK:
            L.kind = LEV_BOX
            box_off[lev] = nbox
            nbox += <int64_t>vol
        else:
            L.kind = LEV_HASH
            nhash += m - m0
    if nbox > 0:
        box = <int32_t*>scratch_get(W, W_BOXT, nbox, sizeof(int32_t))
        if box == NULL:
            return 1
        memset(box, 0xff, nbox * sizeof(int32_t))
    if nhash > 0:
        cap_h = 16
        while cap_h < 2 * nhash:
            cap_h *= 2
            bits += 1
        hs = <HSlot*>scratch_get(W, W_HK, cap_h, sizeof(HSlot))
        if hs == NULL:
            return 1
        memset(hs, 0xff, cap_h * sizeof(HSlot))
        C.hmask = <uint64_t>(cap_h - 1)
        C.hshift = 64 - bits
    C.hslot = hs
    for lev in range(MAX_LEVELS):
        if C.lev[lev].kind == LEV_BOX:
            C.lev[lev].box = box + box_off[lev]
    for m in range(T.ncell):
        lev = <int>(T.occ_key[m] >> LEVEL_SHIFT)
        L = &C.lev[lev]
        if L.kind == LEV_BOX:
            morton_decode(dim, T.occ_key[m] & kcode, cc)
            off = ((cc[0] - L.lo[0]) + <int64_t>L.n[0] * ((cc[1] - L.lo[1])
                                                         + <int64_t>L.n[1] * (cc[2] - L.lo[2])))
            box[box_off[lev] + off] = <int32_t>m
        else:
            slot = <int64_t>hash_slot(T.occ_key[m], C.hshift)
            while hs[slot].key != HASH_EMPTY:
                slot = (slot + 1) & <int64_t>C.hmask
            hs[slot].key = T.occ_key[m]
            hs[slot].cell = m
    return 0
