# Shared nogil helpers of the neighbour kernels (_neighbors.pyx, _neighbors_csr.pyx):
# cache and memory hints (prefetch, streaming stores, huge pages), Morton bit
# interleaving, an LSD radix sort of 64-bit keys, the short-row sort, and the bounding
# support radius of a node's kernel.

from libc.string cimport memset
from libc.math cimport sqrt, cos, acos, isfinite
from libc.stdint cimport int64_t, int32_t, uint32_t, uint64_t, uint8_t
from posix.time cimport clock_gettime, timespec, CLOCK_MONOTONIC

cdef extern from *:
    """
    #if defined(__GNUC__) || defined(__clang__)
    #define SPH_PREFETCH(p) __builtin_prefetch((const void*)(p), 0)
    #define SPH_PREFETCHW(p) __builtin_prefetch((const void*)(p), 1)
    #else
    #define SPH_PREFETCH(p) ((void)0)
    #define SPH_PREFETCHW(p) ((void)0)
    #endif

    #include <stdint.h>
    /* sph_store_pairs asks for the output lines this many int64 (8 lines) ahead */
    #define SPH_PF_AHEAD 64
    /* Streaming (non-temporal) stores for output written once and read much later:
       they skip the read of each destination line that an ordinary store costs. SSE2 is
       part of x86-64, so no compiler flag is needed; elsewhere they are plain stores. */
    #if defined(__SSE2__) && (defined(__x86_64__) || defined(_M_X64))
    #include <emmintrin.h>
    static inline void sph_stream_i64(int64_t* p, int64_t v) {
        _mm_stream_si64((long long*)p, (long long)v);
    }
    static inline void sph_stream_line(void* dst, const void* src) {
        /* 64 bytes, both 16-byte aligned */
        const __m128i* s = (const __m128i*)src;
        __m128i* d = (__m128i*)dst;
        _mm_stream_si128(d, _mm_load_si128(s));
        _mm_stream_si128(d + 1, _mm_load_si128(s + 1));
        _mm_stream_si128(d + 2, _mm_load_si128(s + 2));
        _mm_stream_si128(d + 3, _mm_load_si128(s + 3));
    }
    static inline void sph_stream_fence(void) { _mm_sfence(); }
    /* pi[t] = base + (rows[t] >> jb), pj[t] = rows[t] & (2^jb - 1) for t < M, streamed:
       four entries per step, two int64 per 16-byte store (one per int64 costs twice the
       store slots); pi and pj must share their offset from 16-byte alignment, else one
       int64 per store. Call sph_stream_fence before the output is read. */
    static inline void sph_stream_pairs(const uint32_t* rows, int64_t M, int jb,
                                        int64_t base, int64_t* pi, int64_t* pj) {
        const uint32_t jmask = (uint32_t)((((uint64_t)1) << jb) - 1);
        int64_t t = 0;
        if ((((uintptr_t)pi ^ (uintptr_t)pj) & 15) == 0) {
            const __m128i vm = _mm_set1_epi32((int)jmask), vb = _mm_set1_epi64x(base);
            const __m128i z = _mm_setzero_si128(), sh = _mm_cvtsi32_si128(jb);
            for (; t < M && ((uintptr_t)(pi + t) & 15); t++) {
                _mm_stream_si64((long long*)(pi + t), (long long)(base + (int64_t)(rows[t] >> jb)));
                _mm_stream_si64((long long*)(pj + t), (long long)(rows[t] & jmask));
            }
            for (; t + 3 < M; t += 4) {
                const __m128i e = _mm_loadu_si128((const __m128i*)(rows + t));
                const __m128i j = _mm_and_si128(e, vm), i = _mm_srl_epi32(e, sh);
                _mm_stream_si128((__m128i*)(pi + t), _mm_add_epi64(_mm_unpacklo_epi32(i, z), vb));
                _mm_stream_si128((__m128i*)(pi + t + 2), _mm_add_epi64(_mm_unpackhi_epi32(i, z), vb));
                _mm_stream_si128((__m128i*)(pj + t), _mm_unpacklo_epi32(j, z));
                _mm_stream_si128((__m128i*)(pj + t + 2), _mm_unpackhi_epi32(j, z));
            }
        }
        for (; t < M; t++) {
            _mm_stream_si64((long long*)(pi + t), (long long)(base + (int64_t)(rows[t] >> jb)));
            _mm_stream_si64((long long*)(pj + t), (long long)(rows[t] & jmask));
        }
    }
    /* The same with ordinary stores (output read again soon, still in cache), eight
       entries per step, each destination line asked for SPH_PF_AHEAD entries ahead
       (prefetch for writing): the lines of an output evicted from L2 are then fetched
       while the stores before them retire, instead of one by one as the stores reach
       them (2D, N = 1e4 after a cKDTree run: the finish 0.92 -> 0.78 ms). */
    static inline void sph_store_pairs(const uint32_t* rows, int64_t M, int jb,
                                       int64_t base, int64_t* pi, int64_t* pj) {
        const uint32_t jmask = (uint32_t)((((uint64_t)1) << jb) - 1);
        const __m128i vm = _mm_set1_epi32((int)jmask), vb = _mm_set1_epi64x(base);
        const __m128i z = _mm_setzero_si128(), sh = _mm_cvtsi32_si128(jb);
        int64_t t = 0;
        for (; t + 7 < M; t += 8) {
            if (t + SPH_PF_AHEAD < M) {
                SPH_PREFETCHW(pi + t + SPH_PF_AHEAD);
                SPH_PREFETCHW(pj + t + SPH_PF_AHEAD);
            }
            for (int q = 0; q < 8; q += 4) {
                const __m128i e = _mm_loadu_si128((const __m128i*)(rows + t + q));
                const __m128i j = _mm_and_si128(e, vm), i = _mm_srl_epi32(e, sh);
                _mm_storeu_si128((__m128i*)(pi + t + q), _mm_add_epi64(_mm_unpacklo_epi32(i, z), vb));
                _mm_storeu_si128((__m128i*)(pi + t + q + 2), _mm_add_epi64(_mm_unpackhi_epi32(i, z), vb));
                _mm_storeu_si128((__m128i*)(pj + t + q), _mm_unpacklo_epi32(j, z));
                _mm_storeu_si128((__m128i*)(pj + t + q + 2), _mm_unpackhi_epi32(j, z));
            }
        }
        for (; t < M; t++) {
            pi[t] = base + (int64_t)(rows[t] >> jb);
            pj[t] = (int64_t)(rows[t] & jmask);
        }
    }
    #else
    #include <string.h>
    static inline void sph_stream_i64(int64_t* p, int64_t v) { *p = v; }
    static inline void sph_stream_line(void* dst, const void* src) { memcpy(dst, src, 64); }
    static inline void sph_stream_fence(void) { }
    static inline void sph_store_pairs(const uint32_t* rows, int64_t M, int jb,
                                       int64_t base, int64_t* pi, int64_t* pj) {
        const uint32_t jmask = (uint32_t)((((uint64_t)1) << jb) - 1);
        int64_t t;
        for (t = 0; t < M; t++) {
            pi[t] = base + (int64_t)(rows[t] >> jb);
            pj[t] = (int64_t)(rows[t] & jmask);
        }
    }
    /* without SSE2 there are no streaming stores: plain stores */
    static inline void sph_stream_pairs(const uint32_t* rows, int64_t M, int jb,
                                        int64_t base, int64_t* pi, int64_t* pj) {
        sph_store_pairs(rows, M, jb, base, pi, pj);
    }
    #endif

    /* Large scratch arrays written in scattered order (sorted records, pair buckets) touch
       hundreds of pages at a time: backing them with 2 MB pages keeps those writes from
       missing the TLB. Linux only (madvise); a hint the kernel may ignore. */
    #if defined(__linux__)
    #include <sys/mman.h>
    static inline void sph_hint_huge_pages(void* p, size_t n) {
        const uintptr_t huge = (uintptr_t)1 << 21;
        uintptr_t a = ((uintptr_t)p + huge - 1) & ~(huge - 1);
        uintptr_t e = ((uintptr_t)p + n) & ~(huge - 1);
        if (e > a) (void)madvise((void*)a, e - a, MADV_HUGEPAGE);
    }
    #else
    static inline void sph_hint_huge_pages(void* p, size_t n) { (void)p; (void)n; }
    #endif
    """
    # cache hints for loops whose addresses are known a few iterations ahead
    void prefetch "SPH_PREFETCH"(const void* p) noexcept nogil
    void prefetch_w "SPH_PREFETCHW"(const void* p) noexcept nogil
    # streaming stores: one int64, one 64-byte line (16-byte aligned), then a fence
    # before the data is read again
    void stream_i64 "sph_stream_i64"(int64_t* p, int64_t v) noexcept nogil
    void stream_line "sph_stream_line"(void* dst, const void* src) noexcept nogil
    void stream_fence "sph_stream_fence"() noexcept nogil
    # a sorted block of sink entries (il << jb | j) streamed out as pi = base + il, pj = j
    void stream_pairs "sph_stream_pairs"(const uint32_t* rows, int64_t M, int jb,
                                         int64_t base, int64_t* pi, int64_t* pj) noexcept nogil
    void store_pairs "sph_store_pairs"(const uint32_t* rows, int64_t M, int jb,
                                       int64_t base, int64_t* pi, int64_t* pj) noexcept nogil
    # ask for 2 MB pages behind [p, p + n) (the whole 2 MB pages inside it)
    void hint_huge_pages "sph_hint_huge_pages"(void* p, size_t n) noexcept nogil

cdef enum:
    RADIX_BITS = 11
    RADIX_SIZE = 2048
    # at most this many keys are merge sorted: each radix pass clears and scans
    # RADIX_SIZE counters, which costs more than the n log n merges of a short list
    MERGE_SORT_MAX = 1024


cdef inline double now_seconds() noexcept nogil:
    cdef timespec ts
    # wall time: the search and the finish may run on several threads
    clock_gettime(CLOCK_MONOTONIC, &ts)
    return ts.tv_sec + 1e-9 * ts.tv_nsec


# -- Morton (Z-order) interleaving: 21 bits per axis in 3D, 32 in 2D -----------------------

cdef inline uint64_t spread3(uint64_t v) noexcept nogil:
    v &= <uint64_t>0x1fffff
    v = (v | (v << 32)) & <uint64_t>0x1f00000000ffff
    v = (v | (v << 16)) & <uint64_t>0x1f0000ff0000ff
    v = (v | (v << 8)) & <uint64_t>0x100f00f00f00f00f
    v = (v | (v << 4)) & <uint64_t>0x10c30c30c30c30c3
    v = (v | (v << 2)) & <uint64_t>0x1249249249249249
    return v


cdef inline uint64_t compact3(uint64_t v) noexcept nogil:
    v &= <uint64_t>0x1249249249249249
    v = (v ^ (v >> 2)) & <uint64_t>0x10c30c30c30c30c3
    v = (v ^ (v >> 4)) & <uint64_t>0x100f00f00f00f00f
    v = (v ^ (v >> 8)) & <uint64_t>0x1f0000ff0000ff
    v = (v ^ (v >> 16)) & <uint64_t>0x1f00000000ffff
    v = (v ^ (v >> 32)) & <uint64_t>0x1fffff
    return v


cdef inline uint64_t spread2(uint64_t v) noexcept nogil:
    v &= <uint64_t>0xffffffff
    v = (v | (v << 16)) & <uint64_t>0x0000ffff0000ffff
    v = (v | (v << 8)) & <uint64_t>0x00ff00ff00ff00ff
    v = (v | (v << 4)) & <uint64_t>0x0f0f0f0f0f0f0f0f
    v = (v | (v << 2)) & <uint64_t>0x3333333333333333
    v = (v | (v << 1)) & <uint64_t>0x5555555555555555
    return v


cdef inline uint64_t compact2(uint64_t v) noexcept nogil:
    v &= <uint64_t>0x5555555555555555
    v = (v ^ (v >> 1)) & <uint64_t>0x3333333333333333
    v = (v ^ (v >> 2)) & <uint64_t>0x0f0f0f0f0f0f0f0f
    v = (v ^ (v >> 4)) & <uint64_t>0x00ff00ff00ff00ff
    v = (v ^ (v >> 8)) & <uint64_t>0x0000ffff0000ffff
    v = (v ^ (v >> 16)) & <uint64_t>0xffffffff
    return v


cdef inline uint64_t morton_encode(int dim, int64_t cx, int64_t cy, int64_t cz) noexcept nogil:
    if dim == 3:
        return spread3(<uint64_t>cx) | (spread3(<uint64_t>cy) << 1) | (spread3(<uint64_t>cz) << 2)
    elif dim == 2:
        return spread2(<uint64_t>cx) | (spread2(<uint64_t>cy) << 1)
    return <uint64_t>cx


cdef inline void morton_decode(int dim, uint64_t m, int64_t* c) noexcept nogil:
    if dim == 3:
        c[0] = <int64_t>compact3(m)
        c[1] = <int64_t>compact3(m >> 1)
        c[2] = <int64_t>compact3(m >> 2)
    elif dim == 2:
        c[0] = <int64_t>compact2(m)
        c[1] = <int64_t>compact2(m >> 1)
        c[2] = 0
    else:
        c[0] = <int64_t>m
        c[1] = 0
        c[2] = 0


# -- LSD radix sort of uint64 keys with an int64 payload (11-bit digits) -------------------

cdef inline int merge_sort(uint64_t* keys, int64_t* vals, int64_t n, uint64_t* tk,
                           int64_t* tv) noexcept nogil:
    """Stable ascending sort of keys carrying vals, bottom-up merges between the arrays
    and the scratch ``tk``/``tv``; returns as radix_sort does (the same order: a stable
    sort's result is unique)."""
    cdef uint64_t* sk = keys
    cdef uint64_t* dk = tk
    cdef int64_t* sv = vals
    cdef int64_t* dv = tv
    cdef uint64_t* xk
    cdef int64_t* xv
    cdef int64_t w = 1, lo, mid, hi, a, b, o
    cdef int in_tmp = 0
    while w < n:
        lo = 0
        while lo < n:
            mid = lo + w if lo + w < n else n
            hi = lo + 2 * w if lo + 2 * w < n else n
            a, b, o = lo, mid, lo
            while a < mid and b < hi:
                if sk[b] < sk[a]:
                    dk[o] = sk[b]
                    dv[o] = sv[b]
                    b += 1
                else:
                    dk[o] = sk[a]
                    dv[o] = sv[a]
                    a += 1
                o += 1
            while a < mid:
                dk[o] = sk[a]
                dv[o] = sv[a]
                a += 1
                o += 1
            while b < hi:
                dk[o] = sk[b]
                dv[o] = sv[b]
                b += 1
                o += 1
            lo = hi
        xk = sk
        sk = dk
        dk = xk
        xv = sv
        sv = dv
        dv = xv
        in_tmp = 1 - in_tmp
        w *= 2
    return in_tmp


cdef inline int radix_sort(uint64_t* keys, int64_t* vals, int64_t n, uint64_t* tk, int64_t* tv,
                           int64_t* count) noexcept nogil:
    """Stable ascending sort of keys carrying vals; digits equal in all keys are skipped.

    ``tk``/``tv`` are scratch of n entries, ``count`` of RADIX_SIZE. Returns 1 when the
    sorted data ended up in ``tk``/``tv`` and 0 when it is in ``keys``/``vals``.
    """
    cdef uint64_t allbits = 0, k0
    cdef int64_t i, s, c
    cdef int shift = 0, in_tmp = 0
    cdef uint64_t* sk
    cdef uint64_t* dk
    cdef int64_t* sv
    cdef int64_t* dv
    if n == 0:
        return 0
    if n <= MERGE_SORT_MAX:
        return merge_sort(keys, vals, n, tk, tv)
    k0 = keys[0]
    for i in range(n):
        allbits |= keys[i] ^ k0
    while shift < 64:
        if ((allbits >> shift) & (RADIX_SIZE - 1)) != 0:
            if in_tmp:
                sk = tk
                sv = tv
                dk = keys
                dv = vals
            else:
                sk = keys
                sv = vals
                dk = tk
                dv = tv
            memset(count, 0, RADIX_SIZE * sizeof(int64_t))
            for i in range(n):
                count[(sk[i] >> shift) & (RADIX_SIZE - 1)] += 1
            s = 0
            for i in range(RADIX_SIZE):
                c = count[i]
                count[i] = s
                s += c
            for i in range(n):
                c = <int64_t>((sk[i] >> shift) & (RADIX_SIZE - 1))
                dk[count[c]] = sk[i]
                dv[count[c]] = sv[i]
                count[c] += 1
            in_tmp = 1 - in_tmp
        shift += RADIX_BITS
    return in_tmp


# -- sorting one short row of int64 --------------------------------------------------------

cdef inline void insertion_sort(int64_t* a, int64_t n) noexcept nogil:
    cdef int64_t i, j, v
    for i in range(1, n):
        v = a[i]
        j = i - 1
        while j >= 0 and a[j] > v:
            a[j + 1] = a[j]
            j -= 1
        a[j + 1] = v


cdef inline void sort_row(int64_t* a, int64_t n, int64_t* tmp, int64_t* cnt,
                          int32_t* bid) noexcept nogil:
    """Ascending sort of a short row: one value-range bucket per entry, then insertion.

    ``tmp`` holds n entries, ``cnt`` n + 1 and ``bid`` n. Rows of neighbour indices are
    short (tens to a few hundred entries) and spread fairly evenly over their range, so
    after the bucket pass insertion sort has only the few collisions left to undo; this
    avoids the branch mispredictions that dominate a plain insertion sort of random rows.
    """
    cdef int64_t i, mn, mx, bk, v, descents = 0
    cdef double scale
    if n <= 12:
        insertion_sort(a, n)
        return
    mn = a[0]
    mx = a[0]
    for i in range(1, n):
        v = a[i]
        descents += v < a[i - 1]
        mn = v if v < mn else mn
        mx = v if v > mx else mx
    if descents == 0:
        return
    scale = <double>n / (<double>(mx - mn) + 1.0)
    memset(cnt, 0, (n + 1) * sizeof(int64_t))
    for i in range(n):
        bk = <int64_t>((a[i] - mn) * scale)
        if bk >= n:
            bk = n - 1
        bid[i] = <int32_t>bk
        cnt[bk + 1] += 1
    for i in range(n):
        cnt[i + 1] += cnt[i]
    for i in range(n):
        bk = bid[i]
        tmp[cnt[bk]] = a[i]
        cnt[bk] += 1
    for i in range(n):
        a[i] = tmp[i]
    insertion_sort(a, n)


# -------------------------------------------------------------------------------------
# Bounding support of one node
# -------------------------------------------------------------------------------------

cdef inline double lambda_max_sym3(double a00, double a01, double a02, double a11, double a12,
                             double a22) noexcept nogil:
    # Largest eigenvalue of a symmetric 3x3 matrix by the trigonometric method
    # (O. K. Smith, Commun. ACM 4 (1961) 168).
    cdef double p1 = a01 * a01 + a02 * a02 + a12 * a12
    cdef double q = (a00 + a11 + a22) / 3.0
    cdef double b00 = a00 - q, b11 = a11 - q, b22 = a22 - q
    cdef double p2 = b00 * b00 + b11 * b11 + b22 * b22 + 2.0 * p1
    cdef double p, r, detb, phi, c01, c02, c12
    if p2 <= 0.0:
        return q
    p = sqrt(p2 / 6.0)
    b00 /= p
    b11 /= p
    b22 /= p
    c01 = a01 / p
    c02 = a02 / p
    c12 = a12 / p
    detb = (b00 * (b11 * b22 - c12 * c12) - c01 * (c01 * b22 - c12 * c02)
            + c02 * (c01 * c12 - b11 * c02))
    r = 0.5 * detb
    if r <= -1.0:
        phi = 3.14159265358979323846 / 3.0
    elif r >= 1.0:
        phi = 0.0
    else:
        phi = acos(r) / 3.0
    return q + 2.0 * p * cos(phi)


cdef inline int support2(const double* H, int dim, double ext2, double* r2, uint8_t* aniso,
                         double aniso_margin) noexcept nogil:
    """Squared bounding radius of {r : |H r|^2 <= ext2}; returns 1 if H is unusable."""
    cdef double a, b, c, d, det, m00, m01, m11, lam, tr
    cdef double i00, i01, i02, i10, i11, i12, i20, i21, i22
    cdef int iso
    a = H[0]
    if dim == 1:
        aniso[0] = 0
        r2[0] = ext2 / (a * a)
        return 0 if (isfinite(r2[0]) and r2[0] > 0.0) else 1
    iso = isfinite(a) and a > 0.0
    if iso and dim == 2:
        iso = H[1] == 0.0 and H[2] == 0.0 and H[3] == a
    elif iso:
        iso = (H[1] == 0.0 and H[2] == 0.0 and H[3] == 0.0 and H[5] == 0.0 and H[6] == 0.0
               and H[7] == 0.0 and H[4] == a and H[8] == a)
    if iso:
        aniso[0] = 0
        r2[0] = ext2 / (a * a)
        return 0 if (isfinite(r2[0]) and r2[0] > 0.0) else 1
    aniso[0] = 1
    # R^2 = ext^2 lambda_max(Hinv Hinv^T)
    if dim == 2:
        a = H[0]
        b = H[1]
        c = H[2]
        d = H[3]
        det = a * d - b * c
        if not isfinite(det) or det == 0.0:
            return 1
        m00 = (d * d + b * b) / (det * det)
        m01 = -(d * c + b * a) / (det * det)
        m11 = (c * c + a * a) / (det * det)
        lam = 0.5 * (m00 + m11 + sqrt((m00 - m11) * (m00 - m11) + 4.0 * m01 * m01))
    else:
        i00 = H[4] * H[8] - H[5] * H[7]
        i01 = H[2] * H[7] - H[1] * H[8]
        i02 = H[1] * H[5] - H[2] * H[4]
        i10 = H[5] * H[6] - H[3] * H[8]
        i11 = H[0] * H[8] - H[2] * H[6]
        i12 = H[2] * H[3] - H[0] * H[5]
        i20 = H[3] * H[7] - H[4] * H[6]
        i21 = H[1] * H[6] - H[0] * H[7]
        i22 = H[0] * H[4] - H[1] * H[3]
        det = H[0] * i00 + H[1] * i10 + H[2] * i20
        if not isfinite(det) or det == 0.0:
            return 1
        i00 /= det
        i01 /= det
        i02 /= det
        i10 /= det
        i11 /= det
        i12 /= det
        i20 /= det
        i21 /= det
        i22 /= det
        m00 = i00 * i00 + i01 * i01 + i02 * i02
        m11 = i10 * i10 + i11 * i11 + i12 * i12
        tr = m00 + m11 + i20 * i20 + i21 * i21 + i22 * i22
        lam = lambda_max_sym3(m00, i00 * i10 + i01 * i11 + i02 * i12,
                               i00 * i20 + i01 * i21 + i02 * i22, m11,
                               i10 * i20 + i11 * i21 + i12 * i22,
                               i20 * i20 + i21 * i21 + i22 * i22)
        if lam > tr:  # the trace bounds the largest eigenvalue of a PSD matrix
            lam = tr
    r2[0] = ext2 * lam * (1.0 + aniso_margin)
    return 0 if (isfinite(r2[0]) and r2[0] > 0.0) else 1
