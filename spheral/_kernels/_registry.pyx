# Storage behind StateBase.
#
# Layout: one dict maps every full key to its entry, and a Python list keeps the same keys
# sorted. The sorted list is what makes `keys_with_prefix` an ordered-prefix lookup, as
# Spheral's std::map does for `fields(name)`: bisect to the first key >= prefix and walk
# forward while keys still start with it, so the cost is O(log n + matches), not a scan.
# `version` counts structural changes (insertions and removals) so that derived data, such
# as a resolved policy order, can tell when it is stale.

from bisect import bisect_left


cdef class Registry:
    cdef public dict _storage
    cdef list _sorted
    cdef public long long version

    def __cinit__(self):
        self._storage = {}
        self._sorted = []
        self.version = 0

    cpdef _set(self, str key, object value):
        cdef Py_ssize_t i
        if key not in self._storage:
            i = bisect_left(self._sorted, key)
            self._sorted.insert(i, key)
            self.version += 1
        self._storage[key] = value

    cpdef _replace(self, str key, object value):
        """Replace the entry of an existing key without a structural change."""
        self._storage[key] = value

    cpdef _remove(self, str key):
        cdef Py_ssize_t i
        del self._storage[key]
        i = bisect_left(self._sorted, key)
        del self._sorted[i]
        self.version += 1

    cpdef list keys_with_prefix(self, str prefix):
        """Keys that start with ``prefix``, in sorted order."""
        cdef list out = []
        cdef list keys = self._sorted
        cdef Py_ssize_t i = bisect_left(keys, prefix)
        cdef Py_ssize_t n = len(keys)
        cdef str k
        while i < n:
            k = <str>keys[i]
            if not k.startswith(prefix):
                break
            out.append(k)
            i += 1
        return out

    def _copy_storage_from(self, Registry other):
        self._storage = dict(other._storage)
        self._sorted = list(other._sorted)
        self.version = other.version

    cpdef list sorted_keys(self):
        return list(self._sorted)

    def __contains__(self, key):
        return key in self._storage

    def __len__(self):
        return len(self._storage)


# -- whole-state copies ---------------------------------------------------------------------
#
# The loops of StateBase's snapshots (copy_state_from, copy_changes_from) and of assign, over
# every entry in one call. Fields and float64 arrays, the entries that carry the state, are
# copied here through the buffer protocol (one memcpy per entry, no array views, no Python
# calls); every other entry, and every case outside the ordinary one (a Field of another
# shape or node list, a first snapshot that must clone), is handed back to StateBase, which
# treats it as it always did.

from cpython.buffer cimport (PyBUF_C_CONTIGUOUS, PyBUF_FORMAT, PyBUF_WRITABLE,
                             PyBuffer_Release, PyObject_GetBuffer)
from libc.string cimport memcpy, memset


cdef bint _copy_buffer(object dst, object src) except -1:
    # dst[...] = src for two C-contiguous buffers of equal size; False if they are not
    return _copy_tail(dst, src, 0)


cdef bint _copy_tail(object dst, object src, Py_ssize_t rows) except -1:
    # dst[rows:] = src[rows:] for two C-contiguous buffers of equal size (rows counted
    # along dst's first axis); False if they are not
    cdef Py_buffer bd, bs
    cdef bint ok = False
    cdef Py_ssize_t n = dst.shape[0] if rows else 1, start
    if n == 0 or rows > n:
        return rows == n
    PyObject_GetBuffer(dst, &bd, PyBUF_C_CONTIGUOUS | PyBUF_WRITABLE)
    try:
        PyObject_GetBuffer(src, &bs, PyBUF_C_CONTIGUOUS)
        try:
            if bd.len == bs.len:
                start = (bd.len // n) * rows
                if bd.buf != bs.buf and bd.len > start:
                    memcpy(<char*>bd.buf + start, <char*>bs.buf + start, bd.len - start)
                ok = True
        finally:
            PyBuffer_Release(&bs)
    finally:
        PyBuffer_Release(&bd)
    return ok


cdef bint _refill_field(object mine, object src, object field_type) except -1:
    # StateBase._refill for Fields: same node list, value shape and rows
    if type(src) is not field_type or src._node_list is not mine._node_list \
            or src._shape != mine._shape:
        return False
    if src._zero_pending:
        src._zeroed()
    if src._data.shape[0] != mine._data.shape[0]:
        return False
    if not _copy_buffer(mine._data, src._data):
        return False
    mine._zero_pending = False
    mine.zero_on_demand = src.zero_on_demand
    return True


def snapshot_entries(Registry self, dict previous, dict theirs, object names,
                     object field_type, object ndarray_type):
    """The entry loop of ``StateBase._snapshot_of``, for the entries it can take.

    ``self._storage`` holds the source's entries. For each: a Field not in ``names``
    shares ``theirs``' entry (``theirs`` is a base's storage, or None) when that fits; an
    owned entry of ``previous`` that fits is refilled in place. Returns ``(owned, left)``:
    the owned entries so placed, and the keys left to the caller (to clone or refill).
    """
    cdef dict storage = self._storage
    cdef dict owned = {}
    cdef list left = []
    cdef object key, v, b, mine
    for key, v in list(storage.items()):
        if theirs is not None and type(v) is field_type and v._name not in names:
            b = theirs.get(key)
            if type(b) is field_type and b is not v and b._node_list is v._node_list:
                if b._data.shape == v._data.shape:
                    storage[key] = b
                    continue
        mine = previous.get(key)
        if mine is None or mine is v:
            left.append(key)
            continue
        if type(mine) is field_type:
            if _refill_field(mine, v, field_type):
                storage[key] = mine
                owned[key] = mine
                continue
        elif type(mine) is ndarray_type and type(v) is ndarray_type:
            if mine.dtype == v.dtype and mine.shape == v.shape and mine.flags.writeable \
                    and mine.flags.c_contiguous and v.flags.c_contiguous:
                if _copy_buffer(mine, v):
                    storage[key] = mine
                    owned[key] = mine
                    continue
        left.append(key)
    return owned, left


def assign_entries(Registry self, dict theirs, object ghosts_only, object field_type):
    """The Field part of ``StateBase.assign``: copy every Field entry of ``theirs`` into
    this registry's Field of the same key, in place (ghost rows only for keys in
    ``ghosts_only``). Returns the keys left to the caller: entries that are not Fields, and
    Fields whose copy is not the ordinary case (the caller's ``Field.assign`` raises or
    copies as it always did)."""
    cdef list left = []
    cdef object key, mine, src
    cdef Py_ssize_t ni
    for key, mine in self._storage.items():
        src = theirs[key]
        if mine is src:
            continue
        if type(mine) is not field_type or type(src) is not field_type:
            left.append(key)
            continue
        if key in ghosts_only and not mine._zero_pending:
            # the internal rows are about to be overwritten: the ghost rows only
            if src._zero_pending:
                src._zeroed()
            if src._data.shape != mine._data.shape or not _copy_tail(
                    mine._data, src._data, mine._node_list._n_internal):
                left.append(key)
            continue
        if src._zero_pending:
            src._zeroed()
        if src._data.shape != mine._data.shape or not _copy_buffer(mine._data, src._data):
            left.append(key)
            continue
        mine._zero_pending = False
    return left


# -- enrolment and zeroing ------------------------------------------------------------------


def enroll_fields(Registry self, fields, dict node_lists):
    """Enrol each Field of ``fields`` under ``"name|nodelist"`` (StateBase.key), recording
    its node list in ``node_lists`` (name -> node list, first seen kept). Returns the keys."""
    cdef list keys = []
    cdef object f, nl
    cdef str key, nl_name
    for f in fields:
        nl = f._node_list
        nl_name = nl._name
        key = f._name + "|" + nl_name
        self._set(key, f)
        if nl_name not in node_lists:
            node_lists[nl_name] = nl
        keys.append(key)
    return keys


cdef bint _fill_zero(object arr) except -1:
    cdef Py_buffer b
    PyObject_GetBuffer(arr, &b, PyBUF_C_CONTIGUOUS | PyBUF_WRITABLE)
    try:
        memset(b.buf, 0, b.len)     # +0.0 in every float64
    finally:
        PyBuffer_Release(&b)
    return True


def zero_fields(Registry self, object field_type):
    """``Field.zero()`` of every Field entry (deferred for ``zero_on_demand`` fields), in
    one call; returns the keys of the other entries, for the caller to zero."""
    cdef list left = []
    cdef object key, v
    for key, v in self._storage.items():
        if type(v) is field_type:
            if v.zero_on_demand:
                v._zero_pending = True
            else:
                _fill_zero(v._data)
        else:
            left.append(key)
    return left


# -- internal values of every entry (CheapSynchronousRK2's stored midpoint derivatives) --------
import numbers as _numbers
import numpy as _np


cdef object _internal(object v, object field_type):
    # the internal rows of a Field (a pending zero filled), or the array itself
    if isinstance(v, field_type):
        if v._zero_pending:
            v._zeroed()
        return v._data[:v._node_list._n_internal]
    return v


cdef bint _copy_rows(object head, object full, Py_ssize_t rows, bint to_full) except -1:
    # full[:rows] = head (to_full) or head[...] = full[:rows], for a C-contiguous float64
    # ``head`` of exactly ``rows`` rows of ``full``'s C-contiguous float64 rows; False
    # (nothing copied) for any other layout
    cdef Py_buffer bh, bf
    cdef bint ok = False
    cdef int k
    try:
        PyObject_GetBuffer(head, &bh, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT
                           | (0 if to_full else PyBUF_WRITABLE))
    except (BufferError, ValueError):
        return False
    try:
        try:
            PyObject_GetBuffer(full, &bf, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT
                               | (PyBUF_WRITABLE if to_full else 0))
        except (BufferError, ValueError):
            return False
        try:
            if (bh.ndim >= 1 and bf.ndim == bh.ndim and bh.shape[0] == rows
                    and bf.shape[0] >= rows and bh.format[0] == c'd' and bh.format[1] == 0
                    and bf.format[0] == c'd' and bf.format[1] == 0):
                ok = True
                for k in range(1, bh.ndim):
                    ok = ok and bh.shape[k] == bf.shape[k]
                if ok and bh.len and bh.buf != bf.buf:
                    if to_full:
                        memcpy(bf.buf, bh.buf, bh.len)
                    else:
                        memcpy(bh.buf, bf.buf, bh.len)
        finally:
            PyBuffer_Release(&bf)
    finally:
        PyBuffer_Release(&bh)
    return ok


def save_internal(Registry self, dict previous, object field_type):
    """``{key: copy}`` of the internal values of every Field, of every float array and of
    every number entry; arrays of ``previous`` of the same shape and dtype are refilled in
    place instead of allocated."""
    cdef dict out = {}
    cdef object key, v, src, old
    for key, v in self._storage.items():
        if type(v) is field_type:
            # a Field's internal rows into the array kept for it, without a view of them
            old = previous.get(key)
            if type(old) is _np.ndarray:
                if v._zero_pending:
                    v._zeroed()
                if _copy_rows(old, v._data, v._node_list._n_internal, False):
                    out[key] = old
                    continue
        if isinstance(v, field_type) or type(v) is _np.ndarray:
            src = _internal(v, field_type)
            old = previous.get(key)
            if (type(old) is _np.ndarray and old.shape == src.shape and old.dtype == src.dtype
                    and old.flags.c_contiguous and old.flags.writeable
                    and src.flags.c_contiguous and _copy_buffer(old, src)):
                out[key] = old
            else:
                out[key] = _np.array(src, copy=True)
        elif isinstance(v, _np.ndarray):
            out[key] = v.copy()
        elif isinstance(v, _numbers.Number):
            out[key] = v
    return out


def load_internal(Registry self, dict saved, object field_type):
    """Write ``saved`` (from :func:`save_internal`) into the internal values of this
    registry's Fields and arrays. Returns None, without writing, when some Field or array
    has no saved value of its shape; else the keys of the number entries that ``saved``
    holds (for the caller to enrol)."""
    cdef list numbers_left = []
    cdef list pairs = []
    cdef object key, v, dst, old
    for key, v in self._storage.items():
        if type(v) is field_type:
            old = saved.get(key)
            if type(old) is _np.ndarray and old.shape == (v._node_list._n_internal,) + v._shape:
                pairs.append((v, old))       # its rows written in place below
                continue
        if isinstance(v, field_type) or isinstance(v, _np.ndarray):
            dst = _internal(v, field_type)
            old = saved.get(key)
            if old is None or (old.shape if type(old) is _np.ndarray
                               else _np.shape(old)) != dst.shape:
                return None
            pairs.append((dst, old))
        elif isinstance(v, _numbers.Number) and key in saved:
            numbers_left.append(key)
    for dst, old in pairs:
        if type(dst) is field_type:
            if dst._zero_pending:
                dst._zeroed()
            if _copy_rows(old, dst._data, dst._node_list._n_internal, True):
                continue
            dst = _internal(dst, field_type)
        if not (dst.flags.c_contiguous and type(old) is _np.ndarray and old.flags.c_contiguous
                and old.dtype == dst.dtype and _copy_buffer(dst, old)):
            dst[...] = old
    return numbers_left


def same_objects(tuple a, tuple b):
    """True when the tuples hold the same objects (``is``) in the same places."""
    cdef Py_ssize_t i, n = len(a)
    if len(b) != n:
        return False
    for i in range(n):
        if a[i] is not b[i]:
            return False
    return True


def field_data(tuple fields, object field_type):
    """The storage (``all_values``) of each Field of ``fields``, pending zeros filled; None
    if some entry is not a Field."""
    cdef list out = []
    cdef object f
    for f in fields:
        if not isinstance(f, field_type):
            return None
        if f._zero_pending:
            f._zeroed()
        out.append(f._data)
    return tuple(out)


def claim_data(tuple fields):
    """``Field.overwrite()`` of each field: its storage, a pending zero dropped (the caller
    writes every value it relies on)."""
    cdef list out = []
    cdef object f
    for f in fields:
        f._zero_pending = False
        out.append(f._data)
    return tuple(out)


def policy_signature(Registry self, dict policies):
    """What a State's update order depends on, as one hashable tuple: its registered keys
    and, for every policy key, the policy object's identity and class (the caller keeps the
    policies alive while it keeps the signature, so identities are not reused)."""
    cdef list sig = []
    cdef object name, d, key, p
    for name, d in policies.items():
        for key, p in (<dict>d).items():
            sig.append((key, id(p), type(p)))
    return (tuple(self._sorted), tuple(sig))
