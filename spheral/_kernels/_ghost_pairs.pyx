# Image pairs of the ghost pairs, for the compatible energy's local split.
#
# A pair (i, g) whose ghost g images internal node c = root[g] through the set of boundaries
# S = walls[g] (a bit mask) has the image pair (c, g'), g' the ghost of i through the same
# set. The hydro package (SPH._image_pairs) flags every ghost pair, and takes back the flag
# of those whose image pair is in the pair list with the same separation.
#
# image_pairs() finds the candidates once per pair list: an open-addressing hash table
# (linear probing) from (set, root) to the first ghost with that key in flat order, and a
# binary search of the sorted ghost-pair keys i * n + j of node c for each image pair. The
# connectivity map lists its pairs sorted by (i, j), and the image pair (c, g') of (i, g)
# has c near i, so the searches run in cache; a pair list in another order is sorted first.
# ghost_pair_flags() makes each evaluation's flags from them at the current positions.

import numpy as np

from libc.math cimport fabs, fmax
from libc.stdint cimport int8_t, int64_t, uint8_t, uint64_t

cdef enum:
    _EMPTY = -1


cdef inline uint64_t _mix(uint64_t key) noexcept nogil:
    # the finaliser of splitmix64: spreads consecutive keys over the table
    key = (key ^ (key >> 30)) * <uint64_t>0xbf58476d1ce4e5b9
    key = (key ^ (key >> 27)) * <uint64_t>0x94d049bb133111eb
    return key ^ (key >> 31)


cdef inline Py_ssize_t _slot(const int64_t* keys, uint64_t mask, int64_t key) noexcept nogil:
    # slot holding ``key``, or the empty slot where it would go
    cdef uint64_t s = _mix(<uint64_t>key) & mask
    while keys[s] != _EMPTY and keys[s] != key:
        s = (s + 1) & mask
    return <Py_ssize_t>s


cdef inline bint _contains(const int64_t* a, Py_ssize_t n, int64_t key) noexcept nogil:
    # binary search of the sorted a[0:n], without a data-dependent branch (the comparison
    # selects the next base; rows are short and the branches would be unpredictable)
    cdef Py_ssize_t base = 0, half
    if n == 0:
        return False
    while n > 1:
        half = n // 2
        if a[base + half] <= key:
            base = base + half
        n -= half
    return a[base] == key


def _table_size(Py_ssize_t count):
    cdef Py_ssize_t size = 16
    while size < 2 * count:
        size *= 2
    return size


def image_pairs(const int64_t[::1] pi, const int64_t[::1] pj, const uint8_t[::1] internal,
                const int64_t[::1] root, const int64_t[::1] walls, int8_t[::1] flags):
    """Flag the ghost pairs and list those whose image pair is in the list.

    Parameters
    ----------
    pi, pj : int64 arrays (npairs,)
        Flat node indices of the pairs; a ghost pair has pj a ghost (pi is internal).
    internal : uint8 array (n,)
        1 for internal nodes.
    root, walls : int64 arrays (n,)
        Internal node a node images (itself for internal nodes) and the bit mask of the
        boundaries it images through (0 for internal nodes).
    flags : int8 array (npairs,)
        Output: 1 on every ghost pair, 0 elsewhere.

    Returns
    -------
    (k, i, g, c, g2) : int64 arrays
        The ghost pairs k = (i, g) with g imaged through some boundary, c = root[g]
        internal, g2 the first ghost (in flat order) of i through the same boundary set, and
        (c, g2) a ghost pair of the list.
    """
    cdef Py_ssize_t npairs = pi.shape[0], n = internal.shape[0]
    cdef Py_ssize_t k, a, s, count = 0, nsets = 0, nghost = 0, ncand = 0
    cdef int64_t key, n64 = n
    if pj.shape[0] != npairs or flags.shape[0] != npairs:
        raise ValueError("pi, pj and flags must have one entry per pair")
    if root.shape[0] != n or walls.shape[0] != n:
        raise ValueError("internal, root and walls must have one entry per node")

    # the ghost pairs' indices and keys i * n + j, sorted (the connectivity map's order
    # gives them sorted; any other order is sorted here); the arrays take the pair count
    # of address space, of which only the ghost pairs' part is touched
    gk_arr = np.empty(npairs, dtype=np.int64)
    pkeys_arr = np.empty(npairs, dtype=np.int64)
    cdef int64_t[::1] gk = gk_arr, pkeys = pkeys_arr
    cdef bint ordered = True
    with nogil:
        for k in range(npairs):
            if internal[pj[k]]:
                flags[k] = 0
            else:
                flags[k] = 1
                gk[count] = k
                pkeys[count] = pi[k] * n64 + pj[k]
                if count and pkeys[count] <= pkeys[count - 1]:
                    ordered = False
                count += 1
    gk_arr, pkeys_arr = gk_arr[:count], pkeys_arr[:count]
    if not ordered:
        pkeys_arr = np.sort(pkeys_arr)
    gk, pkeys = gk_arr, pkeys_arr

    # the distinct boundary sets (a handful: walls, edges, corners), numbered in order of
    # first appearance; set_of[a] is the number of ghost a's set, -1 for the others
    set_of_arr = np.full(n, -1, dtype=np.int64)
    cdef int64_t[::1] set_of = set_of_arr
    masks_arr = np.zeros(64, dtype=np.int64)
    cdef int64_t[::1] masks = masks_arr
    cdef Py_ssize_t last = 0
    for a in range(n):
        if walls[a] == 0:
            continue
        nghost += 1
        if nsets and masks[last] == walls[a]:
            set_of[a] = last
            continue
        for s in range(nsets):
            if masks[s] == walls[a]:
                break
        else:
            s = nsets
            if nsets == masks.shape[0]:
                masks_arr = np.concatenate([masks_arr, np.zeros(nsets, dtype=np.int64)])
                masks = masks_arr
            masks[s] = walls[a]
            nsets += 1
        last = s
        set_of[a] = s

    cdef Py_ssize_t q, m
    # row[a]: the first ghost pair (in key order) with i >= a
    row_arr = np.empty(n + 1, dtype=np.int64)
    cdef int64_t[::1] row = row_arr
    with nogil:
        m = 0
        for a in range(n + 1):
            while m < count and pkeys[m] < a * n64:
                m += 1
            row[a] = m

    # (set, root) -> first ghost with that key, in flat order
    cdef Py_ssize_t gsize = _table_size(nghost)
    gkeys_arr = np.full(gsize, _EMPTY, dtype=np.int64)
    gvals_arr = np.empty(gsize, dtype=np.int64)
    cdef int64_t[::1] gkeys = gkeys_arr, gvals = gvals_arr
    cdef uint64_t gmask = gsize - 1
    k_arr, i_arr, g_arr, c_arr, g2_arr = (np.empty(count, dtype=np.int64) for _ in range(5))
    cdef int64_t[::1] out_k = k_arr, out_i = i_arr, out_g = g_arr, out_c = c_arr
    cdef int64_t[::1] out_g2 = g2_arr
    cdef int64_t i, g, c, g2
    with nogil:
        for a in range(n):
            if set_of[a] < 0:
                continue
            key = set_of[a] * n64 + root[a]
            s = _slot(&gkeys[0], gmask, key)
            if gkeys[s] == _EMPTY:
                gkeys[s] = key
                gvals[s] = a
        for q in range(count):
            k = gk[q]
            i = pi[k]
            g = pj[k]
            if set_of[g] < 0:
                continue
            c = root[g]
            if not internal[c]:
                continue
            s = _slot(&gkeys[0], gmask, set_of[g] * n64 + i)
            if gkeys[s] == _EMPTY:
                continue
            g2 = gvals[s]
            # is (c, g2) a ghost pair? (c is near i, so the searches stay in cache)
            if not _contains(&pkeys[row[c]], row[c + 1] - row[c], c * n64 + g2):
                continue
            out_k[ncand] = k
            out_i[ncand] = i
            out_g[ncand] = g
            out_c[ncand] = c
            out_g2[ncand] = g2
            ncand += 1
    return k_arr[:ncand], i_arr[:ncand], g_arr[:ncand], c_arr[:ncand], g2_arr[:ncand]


def ghost_pair_flags(const int8_t[::1] base, const int64_t[::1] k, const int64_t[::1] i,
                     const int64_t[::1] g, const int64_t[::1] c, const int64_t[::1] g2,
                     const double[:, ::1] x, int8_t[::1] out):
    """``out = base``, then 0 for each candidate whose two pairs have the same separation.

    The squared separations |x_i - x_g|^2 and |x_c - x_g2|^2 must agree to a relative
    1e-10 (of the first).
    """
    cdef Py_ssize_t npairs = base.shape[0], m = k.shape[0], d = x.shape[1], q, a
    cdef double d1, d2, t
    if out.shape[0] != npairs:
        raise ValueError("out must have one entry per pair")
    if i.shape[0] != m or g.shape[0] != m or c.shape[0] != m or g2.shape[0] != m:
        raise ValueError("the candidate arrays must have the same length")
    with nogil:
        for q in range(npairs):
            out[q] = base[q]
        for q in range(m):
            d1 = 0.0
            d2 = 0.0
            for a in range(d):
                t = x[i[q], a] - x[g[q], a]
                d1 = d1 + t * t
                t = x[c[q], a] - x[g2[q], a]
                d2 = d2 + t * t
            if fabs(d1 - d2) <= 1e-10 * fmax(d1, 1e-300):
                out[k[q]] = 0
