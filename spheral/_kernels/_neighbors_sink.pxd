# Pair sink of the neighbour search (_neighbors.pyx): turns pairs found in Morton order
# into the pair list sorted by (i, j) in flat numbering, without sorting rows one by one.
#
# Layout
# ------
# Owners i are split into blocks of 2^shift consecutive flat indices; the search appends
# each pair (i, j) to the bucket of i's block as one uint32 entry
# ``(i - block start) << jbits | j`` (j < 2^jbits, shift + jbits <= 32: memory traffic,
# not arithmetic, bounds this stage). A bucket is a linked list of fixed-size chunks cut from
# one pool (``pool[c * chunk : (c + 1) * chunk]`` is chunk c, ``cnext[c]`` the next chunk of
# the same bucket), so no pass is needed to count bucket sizes first.
#
# A search on several threads gives each thread a sink of its own, all with the same
# blocks; a block's entries are then its buckets in every sink.
#
# A block's pairs (about BLOCK_PAIRS entries) fit in L2, so :func:`sink_finish_block` sorts
# each block in cache: an entry orders like its pair, and two counting passes
#
#   1. by the top bits of j (stable), then
#   2. by i - block start (stable),
#
# leave only inversions between entries of one row with equal top bits, which one
# insertion pass over the block removes. Rows of the same block are contiguous in the
# output and blocks follow each other, so pi, pj and the row pointer are written front to
# back, and blocks are independent once each knows where its output starts (the threads
# of the finish take blocks in any order).
#
# The pool and per-bucket arrays live in module memory kept between calls (see
# _neighbors.pyx) so rebuilding connectivity every step reuses mapped pages.

from libc.stdlib cimport malloc, free
from libc.string cimport memset, memcpy
from libc.stdint cimport int64_t, int32_t, uint32_t, uint64_t, uintptr_t

from spheral._kernels._neighbors_util cimport (
    stream_pairs, store_pairs, stream_fence, hint_huge_pages)


cdef struct Sink:
    uint32_t* pool      # entries (i - block start) << jbits | j, chunk by chunk (64-byte aligned)
    void* pool_raw
    int32_t* cnext      # next chunk of the same bucket, -1 at the end
    int64_t ncap        # chunks that fit in both pool and cnext
    int64_t pool_cap    # entries allocated in pool
    int64_t cnext_cap   # entries allocated in cnext
    int64_t nused       # chunks handed out in this build
    int64_t ngrow       # times the pool grew during this build
    int64_t chunk       # entries per chunk (a multiple of 16)
    int64_t* tail       # per bucket: pool index of its next entry
    int64_t* lim        # per bucket: pool index one past its current chunk
    int32_t* head       # per bucket: first chunk, -1 while empty
    int32_t* last       # per bucket: current chunk
    int64_t bcap        # buckets allocated in tail / lim / head / last
    int64_t nbucket
    int shift           # bucket of owner i is i >> shift
    int jbits           # bits of j in an entry
    int64_t lmask       # (1 << shift) - 1


cdef inline void* _alloc64(size_t nbytes, void** raw) noexcept nogil:
    # 64-byte aligned block; ``raw`` receives the pointer to free
    cdef void* r = malloc(nbytes + 64)
    raw[0] = r
    if r == NULL:
        return NULL
    return <void*>((<uintptr_t>r + 63) & ~(<uintptr_t>63))


cdef inline int sink_grow_pool(Sink* K, int64_t nchunks) noexcept nogil:
    cdef void* raw
    cdef uint32_t* p
    cdef int32_t* q
    if nchunks * K.chunk > K.pool_cap:
        p = <uint32_t*>_alloc64(nchunks * K.chunk * sizeof(uint32_t), &raw)
        if p == NULL:
            free(raw)
            return 1
        hint_huge_pages(p, nchunks * K.chunk * sizeof(uint32_t))
        if K.nused > 0:
            memcpy(p, K.pool, K.nused * K.chunk * sizeof(uint32_t))
        free(K.pool_raw)
        K.pool = p
        K.pool_raw = raw
        K.pool_cap = nchunks * K.chunk
    if nchunks > K.cnext_cap:
        q = <int32_t*>malloc(nchunks * sizeof(int32_t))
        if q == NULL:
            return 1
        if K.nused > 0:
            memcpy(q, K.cnext, K.nused * sizeof(int32_t))
        free(K.cnext)
        K.cnext = q
        K.cnext_cap = nchunks
    if nchunks > K.ncap:
        K.ncap = nchunks
    return 0


cdef inline int sink_reset(Sink* K, int64_t n_nodes, int shift, int jbits, int64_t chunk,
                           int64_t expected) noexcept nogil:
    """Empty buckets for owners 0 .. n_nodes - 1 (partners below 2^jbits, shift + jbits
    <= 32); room for about ``expected`` pairs."""
    cdef int64_t b, nb = ((n_nodes - 1) >> shift) + 1 if n_nodes > 0 else 0
    if nb > K.bcap:
        free(K.tail)
        free(K.lim)
        free(K.head)
        free(K.last)
        K.tail = <int64_t*>malloc(nb * sizeof(int64_t))
        K.lim = <int64_t*>malloc(nb * sizeof(int64_t))
        K.head = <int32_t*>malloc(nb * sizeof(int32_t))
        K.last = <int32_t*>malloc(nb * sizeof(int32_t))
        K.bcap = nb
        if K.tail == NULL or K.lim == NULL or K.head == NULL or K.last == NULL:
            K.bcap = 0
            return 1
    K.nbucket = nb
    K.shift = shift
    K.jbits = jbits
    K.lmask = ((<int64_t>1) << shift) - 1
    K.nused = 0
    K.ngrow = 0
    # the pool kept from earlier builds is cut into chunks of this build's size
    K.chunk = chunk
    K.ncap = K.pool_cap // chunk
    if K.ncap > K.cnext_cap:
        K.ncap = K.cnext_cap
    for b in range(nb):
        K.tail[b] = 0
        K.lim[b] = 0
        K.head[b] = -1
        K.last[b] = -1
    return sink_grow_pool(K, expected // chunk + nb + 1)


cdef inline void sink_free(Sink* K) noexcept nogil:
    free(K.pool_raw)
    free(K.cnext)
    free(K.tail)
    free(K.lim)
    free(K.head)
    free(K.last)
    memset(K, 0, sizeof(Sink))


cdef inline int64_t sink_new_chunk(Sink* K, int64_t b) noexcept nogil:
    cdef int64_t c
    if K.nused == K.ncap:
        if K.nused >= 2147483647 or sink_grow_pool(K, K.ncap + K.ncap // 2 + 16):
            return -1
        K.ngrow += 1
    c = K.nused
    K.nused += 1
    K.cnext[c] = -1
    if K.head[b] < 0:
        K.head[b] = <int32_t>c
    else:
        K.cnext[K.last[b]] = <int32_t>c
    K.last[b] = <int32_t>c
    K.tail[b] = c * K.chunk
    K.lim[b] = c * K.chunk + K.chunk
    return K.tail[b]


cdef inline int sink_push(Sink* K, int64_t i, int64_t j) noexcept nogil:
    """Append the pair (owner i, partner j), both flat indices; 1 when out of memory."""
    cdef int64_t b = i >> K.shift
    cdef int64_t t = K.tail[b]
    if t == K.lim[b]:
        t = sink_new_chunk(K, b)
        if t < 0:
            return 1
    K.pool[t] = <uint32_t>(((i & K.lmask) << K.jbits) | j)
    K.tail[b] = t + 1
    return 0


cdef inline int64_t sink_bucket_size(const Sink* K, int64_t b) noexcept nogil:
    cdef int64_t c = K.head[b], n = 0
    while c >= 0:
        if K.cnext[c] >= 0:
            n += K.chunk
        else:
            n += K.tail[b] - c * K.chunk
        c = K.cnext[c]
    return n


cdef inline void _sort_u32(uint32_t* a, int64_t n) noexcept nogil:
    # insertion sort for data ordered up to a few neighbouring inversions
    cdef int64_t i, k
    cdef uint32_t v
    for i in range(1, n):
        v = a[i]
        if v < a[i - 1]:
            k = i - 1
            while k >= 0 and a[k] > v:
                a[k + 1] = a[k]
                k -= 1
            a[k + 1] = v


cdef inline void sink_finish_block(const Sink* Ks, int nsinks, int64_t b, int64_t n_nodes,
                                   int nhi_bits, int64_t* pi, int64_t* pj, int64_t* ptr,
                                   int64_t out, uint32_t* tmp, uint32_t* rows, int64_t* chi,
                                   int64_t* crow, int stream) noexcept nogil:
    """Write block ``b``'s sorted pairs to ``pi[out:]``, ``pj[out:]`` and its rows of the row
    pointer ``ptr`` (``ptr[0] = 0`` is the caller's).

    The block's entries are bucket ``b`` of each of the ``nsinks`` sinks ``Ks`` (one per
    thread of the search, all reset alike). An entry ``il << jbits | j`` orders exactly like
    the pair (base + il, j), so a block is sorted once its entries are: a stable counting
    pass by the top ``nhi_bits`` bits of j (pool -> tmp, counting the rows on the way: the
    entries are then in no particular row order, so no counter is incremented twice in a
    row), a stable one by il (tmp -> rows), and an insertion pass over the block for the
    few pairs of a row that share those top bits. The pairs are unique, so the result does
    not depend on which sink found which pair. ``tmp`` and ``rows`` hold the block, ``chi``
    2^nhi_bits + 1 and ``crow`` 2^shift + 1 entries. With ``stream`` pi and pj are written
    with streaming stores (outputs larger than cache), fenced before returning.
    """
    cdef const Sink* K = Ks
    cdef int64_t c, t, e0, e1, M, base, nn, il, k, nhi
    cdef int s
    cdef uint32_t e
    cdef int jb = K.jbits, jshift = K.jbits - nhi_bits
    cdef uint32_t jmask = <uint32_t>(((<uint64_t>1) << K.jbits) - 1)
    cdef const uint32_t* pool
    nhi = (<int64_t>1) << nhi_bits
    base = b << K.shift
    nn = K.lmask + 1
    if base + nn > n_nodes:
        nn = n_nodes - base
    memset(crow, 0, (nn + 1) * sizeof(int64_t))
    memset(chi, 0, (nhi + 1) * sizeof(int64_t))
    M = 0
    for s in range(nsinks):
        K = Ks + s
        pool = K.pool
        c = K.head[b]
        while c >= 0:
            e0 = c * K.chunk
            e1 = e0 + K.chunk if K.cnext[c] >= 0 else K.tail[b]
            for t in range(e0, e1):
                chi[((pool[t] & jmask) >> jshift) + 1] += 1
            M += e1 - e0
            c = K.cnext[c]
    for k in range(nhi):
        chi[k + 1] += chi[k]
    for s in range(nsinks):
        K = Ks + s
        pool = K.pool
        c = K.head[b]
        while c >= 0:
            e0 = c * K.chunk
            e1 = e0 + K.chunk if K.cnext[c] >= 0 else K.tail[b]
            for t in range(e0, e1):
                e = pool[t]
                k = <int64_t>((e & jmask) >> jshift)
                tmp[chi[k]] = e
                chi[k] += 1
                crow[(e >> jb) + 1] += 1
            c = K.cnext[c]
    # row starts in the block: crow[il] is the start of row base + il
    crow[0] = 0
    for il in range(nn):
        crow[il + 1] += crow[il]
        ptr[base + il + 1] = out + crow[il + 1]
    for t in range(M):
        e = tmp[t]
        il = <int64_t>(e >> jb)
        rows[crow[il]] = e
        crow[il] += 1
    _sort_u32(rows, M)
    # The block was assembled in cache (the output pages are not: scattering into
    # them would stall on a miss per line); write pi and pj front to back, four
    # entries per step. Ordinary stores ask for their lines ahead: after other work
    # has evicted the output from L2 (it is the memory of the previous build's pair
    # list, from the pool) the reads of those lines otherwise wait one by one.
    if stream:
        stream_pairs(rows, M, jb, base, pi + out, pj + out)
        stream_fence()
    else:
        store_pairs(rows, M, jb, base, pi + out, pj + out)
