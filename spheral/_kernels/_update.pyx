# The policy-application loop of State.update.
#
# `resolve_order` turns the policy map {field name: {full key: policy}} into one list of
# (key, policy) pairs in dependency order, following Spheral's State::update: a policy may
# fire once none of its declared dependencies (field names, its own included, so that a
# policy depending on its own field is a cycle, as in Spheral) is still waiting; a field's
# wildcard policy ("name|*") fires before its per-node-list ones; a field
# name stops waiting when all of its policies have fired. Passes repeat until every policy has
# fired; a pass without progress means a cycle. Within a pass, field names are visited in
# sorted order (Spheral's std::map order), so the result is deterministic. The order depends
# only on the policy map, so State caches it.
#
# `apply_policies` runs that list. Built-in policies check finiteness before they write;
# for any other policy the loop snapshots the target field(s) first, checks them after the
# call, and restores them if the policy raised or produced NaN/inf.

from spheral.errors import CircularDependencyError, PolicyError, SpheralError


def resolve_order(dict policies, str wildcard_suffix):
    cdef list remaining = []
    cdef dict waiting_count = {}
    cdef set fired_wildcards = set()
    cdef str name, key
    cdef list keys, still, order = []
    cdef bint progress, ready
    cdef object policy
    for name in sorted(policies):
        keys = sorted(policies[name])
        wildcard = name + wildcard_suffix
        if wildcard in policies[name]:
            keys.remove(wildcard)
            keys.insert(0, wildcard)
        waiting_count[name] = len(keys)
        for key in keys:
            remaining.append((name, key, policies[name][key]))
    while remaining:
        progress = False
        still = []
        for name, key, policy in remaining:
            ready = True
            for dep in policy.dependencies:
                # a dependency on the policy's own field name can never be met (Spheral's
                # State::update reports it as a cycle too)
                if waiting_count.get(dep, 0) > 0:
                    ready = False
                    break
            if ready and not key.endswith(wildcard_suffix):
                wildcard = name + wildcard_suffix
                if wildcard in policies[name] and wildcard not in fired_wildcards:
                    ready = False
            if ready:
                order.append((key, policy))
                waiting_count[name] -= 1
                if key.endswith(wildcard_suffix):
                    fired_wildcards.add(key)
                progress = True
            else:
                still.append((name, key, policy))
        if not progress:
            lines = []
            seen = set()
            for name, key, policy in still:
                if key in seen:
                    continue
                seen.add(key)
                own = (f" (its own field name {name!r}: a policy cannot wait for itself)"
                       if name in policy.dependencies else "")
                lines.append(f"  {key!r} ({type(policy).__name__}) depends on "
                             f"{list(policy.dependencies)}{own}")
            raise CircularDependencyError(
                "State.update: the update-policy dependency graph is circular; these policies "
                "could not fire:\n" + "\n".join(lines)
            )
        remaining = still
    return order


def apply_policies(list order, object state, object derivs, double multiplier, double t,
                   double dt, bint time_advance_only, bint dependent_only,
                   object snapshot, object restore, object check):
    """Run ``order``, every policy through its own methods (``State.compiled_ops`` off)."""
    apply_compiled(order, state, derivs, multiplier, t, dt, time_advance_only,
                   dependent_only, snapshot, restore, check, _OWN_METHODS, _own_methods, None)


cdef dict _OWN_METHODS = {}

# policy class -> whether its _checks_finite covers the update methods it runs
cdef dict _TRUST = {}


cdef bint _trusts_own_check(object policy):
    """True when the policy's own methods check finiteness before writing
    (``_checks_finite``), so State need not snapshot and check around them: the flag must
    be declared by the class that defines those methods or by a subclass of it, and the
    object must not carry methods of its own. A subclass that overrides ``update`` of a
    built-in policy without declaring the flag again is checked by State."""
    cdef object cls = type(policy), d
    cdef object ok = _TRUST.get(cls)
    if ok is None:
        mro = cls.__mro__
        def first(name):
            for k, c in enumerate(mro):
                if name in c.__dict__:
                    return k
            return len(mro)
        ok = bool(getattr(cls, "_checks_finite", False)) and (
            first("_checks_finite") <= min(first("update"), first("update_as_increment")))
        _TRUST[cls] = ok
    if not ok:
        return False
    d = getattr(policy, "__dict__", None)
    return not (d and ("update" in d or "update_as_increment" in d))


def _own_methods(cls):
    return 0


# -- compiled policy ops --------------------------------------------------------------------
#
# A policy whose class keeps the standard family's arithmetic (spheral.state.policies
# resolves that once per class: no override of its update methods outside that module) is
# applied here, with the same lookups, checks and arithmetic as its own methods, but
# without a Python call. Whenever the op meets anything but the ordinary case (a missing,
# ambiguous or mismatched derivative, a non-Field entry, a non-finite result, bounds that
# are not plain numbers), it writes nothing and the policy's own method runs instead, which
# raises what it always raised or handles the case itself.

import numpy as np

from cpython.buffer cimport (PyBUF_C_CONTIGUOUS, PyBUF_FORMAT, PyBUF_WRITABLE,
                             PyBuffer_Release, PyObject_GetBuffer)

from spheral._kernels._policy_ops cimport (apply_op, OP_INCREMENT, OP_INCREMENT_BOUNDED,
                                           OP_MAX_REPLACE, OP_REPLACE, OP_REPLACE_BOUNDED)
from spheral._kernels cimport _eos as _eos_c
from spheral._kernels import _eos
from spheral._kernels import _sph
from spheral._kernels import _policy_ops as _c
import spheral.threads as _threads

cdef enum:
    K_PYTHON = 0
    K_INCREMENT = 1
    K_INCREMENT_BOUNDED = 2
    K_PURE_REPLACE = 3
    K_REPLACE = 4
    K_PURE_REPLACE_BOUNDED = 5
    K_REPLACE_BOUNDED = 6
    K_MAX_REPLACE = 7
    K_EOS_PRESSURE = 8
    K_EOS_SOUND_SPEED = 9
    K_COMPATIBLE_ENERGY = 10


cdef object _flat_internal(object field):
    # the internal values of a Field as a flat float64 array (None if pending a zero)
    if field._zero_pending:
        field._zeroed()
    return field._data[:field._node_list._n_internal].reshape(-1)


cdef Py_ssize_t _NOT_PLAIN = -3


cdef bint _plain_rows(Py_buffer* v, Py_ssize_t rows) noexcept:
    # a float64 buffer (taken C-contiguous) with at least ``rows`` rows
    return v.ndim >= 1 and v.shape[0] >= rows and v.format[0] == c'd' and v.format[1] == 0


cdef bint _scalar_rows(Py_buffer* v, Py_ssize_t rows) noexcept:
    # ... of one value per row
    return _plain_rows(v, rows) and v.len == 8 * v.shape[0]


cdef Py_ssize_t _field_op(int op, object dst, object src, double m, double lo,
                          double hi) except -2:
    # the op of _policy_ops.apply_op over the internal values of the Fields dst (written)
    # and src (the same node list and value shape), read in place through the buffer
    # protocol: -1 when done, the first bad flat index when nothing was written, or
    # _NOT_PLAIN when the storage is not two C-contiguous float64 arrays of equal size
    # (numpy refuses a buffer with ValueError or BufferError)
    cdef Py_buffer bd, bs
    cdef Py_ssize_t rows = dst._node_list._n_internal, n = 0, bad = _NOT_PLAIN
    cdef object a, b
    if dst._zero_pending:
        dst._zeroed()
    if src._zero_pending:
        src._zeroed()
    a = dst._data
    b = src._data
    try:
        PyObject_GetBuffer(a, &bd, PyBUF_C_CONTIGUOUS | PyBUF_WRITABLE | PyBUF_FORMAT)
    except (BufferError, ValueError):
        return _NOT_PLAIN
    try:
        try:
            PyObject_GetBuffer(b, &bs, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT)
        except (BufferError, ValueError):
            return _NOT_PLAIN
        try:
            if (_plain_rows(&bd, rows) and _plain_rows(&bs, rows) and bd.len == bs.len
                    and bd.shape[0] == bs.shape[0]):
                if bd.shape[0] > 0:
                    n = (bd.len // 8 // bd.shape[0]) * rows
                with nogil:
                    bad = apply_op(op, <double*>bd.buf, <const double*>bs.buf, m, lo, hi, n)
        finally:
            PyBuffer_Release(&bs)
    finally:
        PyBuffer_Release(&bd)
    return bad


cdef bint _number(object v):
    return type(v) is float or type(v) is int


cdef bint _compiled(int kind, str key, object policy, object state, object derivs,
                    double m, bint time_advance_only, object field_type,
                    dict kinds) except -1:
    cdef object f, nl, df, new, flat, acc, dflat, bounds, lo_v, hi_v, k
    cdef list dkeys
    cdef str name, suffix, sep, nl_name
    cdef double lo = 0.0, hi = 0.0
    cdef bint wildcard, bounded
    cdef Py_ssize_t bad
    if kind == K_COMPATIBLE_ENERGY:
        if time_advance_only:
            # the increment fallback (the policy's update_as_increment): its plain
            # increment of the one energy field, when that is a standard compiled one
            keys = state.keys_with_prefix("specific thermal energy|")
            inc = getattr(policy, "_increment", None)
            d = getattr(inc, "__dict__", None)
            if (len(keys) != 1 or kinds.get(type(inc)) != K_INCREMENT
                    or (d is not None and ("update" in d or "update_as_increment" in d))):
                return False
            return _compiled(K_INCREMENT, keys[0], inc, state, derivs, m, False, field_type,
                             kinds)
        return _compatible_op(key, policy, state, derivs, m, field_type)
    f = state._storage.get(key)
    if type(f) is not field_type:
        return False
    nl = f._node_list
    if kind == K_EOS_PRESSURE or kind == K_EOS_SOUND_SPEED:
        return _eos_op(kind, f, nl, state._storage, field_type)
    if time_advance_only:
        if kind == K_REPLACE:
            kind = K_INCREMENT
            policy = policy._increment_policy
        elif kind == K_REPLACE_BOUNDED:
            kind = K_INCREMENT_BOUNDED
            policy = policy._increment_policy
    bounded = kind == K_INCREMENT_BOUNDED or kind == K_PURE_REPLACE_BOUNDED \
        or kind == K_REPLACE_BOUNDED
    if bounded:
        bounds = policy.bounds
        lo_v = bounds.min_value
        hi_v = bounds.max_value
        if not (_number(lo_v) and _number(hi_v)):
            return False
        lo = lo_v
        hi = hi_v
    if kind == K_INCREMENT or kind == K_INCREMENT_BOUNDED:
        wildcard = policy.wildcard_derivs
        name, sep, nl_name = key.rpartition("|")
        if not sep:
            return False
        suffix = "|" + nl_name
        dkeys = [k for k in derivs.keys_with_prefix("delta " + name) if k.endswith(suffix)]
        if not dkeys:
            if not wildcard:
                return False
            if kind == K_INCREMENT:
                return True                 # no rate on this node list: a no-op
        elif len(dkeys) > 1 and not wildcard:
            return False
        acc = None
        for k in dkeys:
            df = derivs._storage.get(k)
            if type(df) is not field_type or df._node_list is not nl or df._shape != f._shape:
                return False
        if len(dkeys) == 1:
            bad = _field_op(OP_INCREMENT if kind == K_INCREMENT else OP_INCREMENT_BOUNDED, f,
                            df, m, lo, hi)
            if bad != _NOT_PLAIN:
                return bad < 0
        flat = _flat_internal(f)
        if not dkeys:
            acc = np.zeros(flat.shape[0])
        elif len(dkeys) == 1:
            acc = _flat_internal(derivs._storage[dkeys[0]])
        else:
            acc = _flat_internal(derivs._storage[dkeys[0]]).copy()
            for k in dkeys[1:]:
                dflat = _flat_internal(derivs._storage[k])
                _c.accumulate(acc, dflat)
        if kind == K_INCREMENT:
            bad = _c.increment(flat, acc, m)
        else:
            bad = _c.increment_bounded(flat, acc, m, lo, hi)
        return bad < 0
    # replacements: derivs["new " + key]
    new = derivs._storage.get("new " + key)
    if type(new) is not field_type or new._node_list is not nl or new._shape != f._shape:
        return False
    bad = _field_op(OP_REPLACE if kind == K_PURE_REPLACE or kind == K_REPLACE
                    else OP_MAX_REPLACE if kind == K_MAX_REPLACE else OP_REPLACE_BOUNDED,
                    f, new, 0.0, lo, hi)
    if bad != _NOT_PLAIN:
        return bad < 0
    flat = _flat_internal(f)
    dflat = _flat_internal(new)
    if kind == K_PURE_REPLACE or kind == K_REPLACE:
        bad = _c.replace(flat, dflat)
    elif kind == K_MAX_REPLACE:
        bad = _c.max_replace(flat, dflat)
    else:
        bad = _c.replace_bounded(flat, dflat, lo, hi)
    return bad < 0


cdef bint _eos_op(int kind, object f, object nl, dict storage, object field_type) except -1:
    # PressurePolicy / SoundSpeedPolicy with an EOS that has a compiled form
    cdef object rho, eps, eos, method, form, bad
    rho = storage.get("mass density|" + nl._name)
    eps = storage.get("specific thermal energy|" + nl._name)
    if type(rho) is not field_type or type(eps) is not field_type or f._shape != () \
            or rho._node_list is not nl or eps._node_list is not nl \
            or rho._shape != () or eps._shape != ():
        return False
    eos = getattr(nl, "eos", None)
    method = getattr(eos, "fused_form", None)
    if method is None:
        return False
    form = method()
    if form is None:
        return False
    bad = _eos_buffers(kind, form, f, rho, eps, nl._n_internal)
    if bad != _NOT_PLAIN:
        return bad < 0
    if kind == K_EOS_PRESSURE:
        bad = _eos.update_pressure(form, _flat_internal(rho), _flat_internal(eps),
                                   _flat_internal(f))
    else:
        bad = _eos.update_sound_speed(form, _flat_internal(eps), _flat_internal(f))
    return bad < 0


cdef Py_ssize_t _eos_buffers(int kind, tuple form, object f, object rho, object eps,
                             Py_ssize_t n) except -2:
    # the EOS op on the first n values of the scalar Fields, read in place: as _field_op
    # (-1 done, the first bad index, or _NOT_PLAIN for storage the buffers cannot take)
    cdef Py_buffer bf, br, be
    cdef Py_ssize_t bad = _NOT_PLAIN
    cdef int got = 0
    for x in (f, rho, eps):
        if x._zero_pending:
            x._zeroed()
    try:
        PyObject_GetBuffer(f._data, &bf, PyBUF_C_CONTIGUOUS | PyBUF_WRITABLE | PyBUF_FORMAT)
        got = 1
        PyObject_GetBuffer(rho._data, &br, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT)
        got = 2
        PyObject_GetBuffer(eps._data, &be, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT)
        got = 3
        if _scalar_rows(&bf, n) and _scalar_rows(&br, n) and _scalar_rows(&be, n):
            if kind == K_EOS_PRESSURE:
                bad = _eos_c.pressure_into(form, <const double*>br.buf,
                                           <const double*>be.buf, <double*>bf.buf, n)
            else:
                bad = _eos_c.sound_speed_into(form, <const double*>be.buf,
                                              <double*>bf.buf, n)
    except (BufferError, ValueError):
        bad = _NOT_PLAIN
    finally:
        if got >= 3:
            PyBuffer_Release(&be)
        if got >= 2:
            PyBuffer_Release(&br)
        if got >= 1:
            PyBuffer_Release(&bf)
    return bad


cdef bint _compatible_op(str key, object policy, object state, object derivs, double m,
                         object field_type) except -1:
    # SpecificThermalEnergyPolicy.update for one fluid node list without a conduction
    # rate: its lookups and checks, the ghost refresh of velocity (and energy, for the
    # monotone split) it asks its package for, and the compiled pair pass that applies
    # the increment (check, then write)
    cdef object pairs, f, nl, vel, mass, acc, rate, out, refresh, sched
    cdef list keys
    cdef str name, eps_prefix = "specific thermal energy|"
    cdef Py_ssize_t n_total
    cdef bint monotone
    if not key.endswith("|*"):
        return False
    keys = state.keys_with_prefix(eps_prefix)
    if len(keys) != 1:
        return False
    f = state._storage.get(keys[0])
    pairs = derivs._storage.get("pair-wise accelerations")
    if type(f) is not field_type or pairs is None or pairs._zero_pending:
        return False
    nl = f._node_list
    name = nl._name
    if tuple(pairs.node_lists) != (name,):
        return False
    vel = state._storage.get("velocity|" + name)
    mass = state._storage.get("mass|" + name)
    acc = derivs._storage.get("delta velocity hydro|" + name)
    rate = derivs._storage.get("delta specific thermal energy|" + name)
    for x in (vel, mass, acc, rate):
        if type(x) is not field_type or x._node_list is not nl or x._zero_pending:
            return False
    if len(derivs.keys_with_prefix("delta specific thermal energy")) != 1:
        return False        # more energy rates than the hydro's: the policy sums them
    n_total = pairs.offsets[-1]
    if mass._data.shape[0] != n_total or f._zero_pending:
        return False
    refresh = policy._refresh_ghosts
    monotone = policy.weighting == "monotone"
    predicted = policy.weighting == "predicted"
    # (on a divided problem every rank takes part in the refresh, as in the policy's own
    # method: it is an exchange)
    if refresh is not None and (nl._n_ghost or nl.divided) and not predicted:
        refresh([vel, f] if monotone else [vel])
    u = f._data if monotone else None
    if predicted:
        # the velocity's ghosts in the same refresh as the predicted energies'
        u = policy.predicted_energies([f], [rate], m, also=(vel,))[0]._data
    out = policy._rate_buffer(n_total)
    # looked up on _sph at each call, where the benchmarks time it as the energy pass
    sched = _threads._at_most_now(pairs.schedule)
    return _sph.compatible_energy(pairs.i, pairs.j, vel._data.shape[1], mass._data, vel._data,
                              acc._data, rate._data, pairs._values, pairs.local, 0.5 * m, out,
                              zero=True, eps=f._data[:nl._n_internal], multiplier=m,
                              blocks=sched["blocks"], ghost_rows=sched["ghost_rows"],
                              nthreads=sched["nthreads"],
                              u=u) < 0


def apply_compiled(list order, object state, object derivs, double multiplier, double t,
                   double dt, bint time_advance_only, bint dependent_only,
                   object snapshot, object restore, object check, dict kinds,
                   object resolve_kind, object field_type):
    """``apply_policies`` with the standard family's ops compiled (see above).

    ``kinds`` maps a policy class to its op (0: its own methods), filled by
    ``resolve_kind(cls)`` on first sight.
    """
    cdef Py_ssize_t k, n = len(order)
    cdef str key
    cdef object policy, saved, kind_obj, d
    cdef double m, tdt
    cdef int kind
    for k in range(n):
        key, policy = order[k]
        m = multiplier
        tdt = dt
        kind_obj = kinds.get(type(policy))
        if kind_obj is None:
            kind_obj = resolve_kind(type(policy))
            kinds[type(policy)] = kind_obj
        kind = kind_obj
        if kind != K_PYTHON:
            d = getattr(policy, "__dict__", None)
            if d is not None and ("update" in d or "update_as_increment" in d):
                kind = K_PYTHON           # this object has methods of its own
        if dependent_only and (kind == K_INCREMENT or kind == K_INCREMENT_BOUNDED
                               or (kind == K_PYTHON and policy.independent())):
            # (the EOS and replacement ops are dependent: they keep multiplier and dt)
            m = 0.0
            tdt = 0.0
        if kind != K_PYTHON and _compiled(kind, key, policy, state, derivs, m,
                                          time_advance_only, field_type, kinds):
            continue
        saved = None
        if not _trusts_own_check(policy):
            saved = snapshot(key)
        try:
            if time_advance_only:
                policy.update_as_increment(key, state, derivs, m, t, tdt)
            else:
                policy.update(key, state, derivs, m, t, tdt)
            if saved is not None:
                check(key, policy)
        except SpheralError:
            if saved is not None:
                restore(key, saved)
            raise
        except Exception as exc:
            if saved is not None:
                restore(key, saved)
            raise PolicyError(
                f"update policy {type(policy).__name__} for key {key!r} raised "
                f"{type(exc).__name__}: {exc}"
            ) from exc
