"""Contract check of physics packages: do their state, derivatives and policies fit together?

The derivative and replacement conventions of the update policies are string conventions
(the derivative naming contract): nothing ties ``"delta velocity gravity|gas"`` to the
velocity policy except its name. A mismatch would otherwise surface as an error deep inside
``State.update`` at the first step, one problem at a time. This module registers the
packages into a fresh State and StateDerivatives exactly as an integrator does, and reports
every problem at once, each naming the package, the key and the node list.

Rules checked:

1. every increment policy (``IncrementState`` and family, and the increment fallback of
   ``ReplaceState``/``ReplaceBoundedState`` used in predictor stages) finds ``"delta <name>"``
   derivative fields on its own node list; a non-wildcard one exactly one;
2. every replacement policy (``PureReplaceState`` family) finds its ``"new <key>"`` field;
3. derivative and replacement entries are Fields on the same node list with the same value
   shape as the state field;
4. every dependency names a policy-controlled field;
5. the dependency graph between field names has no cycle;
6. every ``"delta ..."`` derivative is read by some policy on its node list (otherwise the
   contribution would be silently dropped);
7. a declared ``hook_writes`` (the fields a package's ``pre_step_initialize``,
   ``initialize`` and ``finalize_derivatives`` may change) names fields the State holds (a
   misspelt name would leave the real field out of the integrators' restore points).

Attribution: packages are registered one at a time into the same registries; a policy or
derivative entry belongs to the last package that enrolled it.
"""

import difflib
from typing import NamedTuple

from .errors import ContractError
from .field import Field
from .field_names import INCREMENT_PREFIX, KEY_SEPARATOR, WILDCARD
from .physics.base import hook_writes_problems

__all__ = ["ContractProblem", "check_package", "find_problems"]

_WILDCARD_SUFFIX = KEY_SEPARATOR + WILDCARD


class ContractProblem(NamedTuple):
    """One contract violation: the package at fault, the key and node list, what is wrong."""

    package: str
    key: str
    node_list: str
    message: str

    def __str__(self):
        return (f"package {self.package!r}, key {self.key!r}, node list {self.node_list!r}: "
                f"{self.message}")


def _label(package):
    try:
        return str(package.label())
    except Exception:  # a broken label() must not hide the real problems
        return type(package).__name__


def _as_packages(package):
    from .physics import Physics

    if isinstance(package, Physics):
        return [package]
    try:
        packages = list(package)
    except TypeError:
        raise ContractError(
            f"check takes a spheral.Physics package or a sequence of them, got "
            f"{type(package).__name__}") from None
    bad = [type(p).__name__ for p in packages if not isinstance(p, Physics)]
    if bad:
        raise ContractError(f"check: these are not spheral.Physics packages: {bad}")
    return packages


def _register(packages, db):
    """Register packages one by one; return state, derivs, who enrolled what, and errors."""
    from .state import State, StateDerivatives

    state, derivs = State(db), StateDerivatives(db)
    policy_owner, deriv_owner = {}, {}
    problems = []
    for package in packages:
        label = _label(package)
        # hold the objects themselves: comparing ids of freed objects could alias
        before_pol = {k: p for d in state.policies.values() for k, p in d.items()}
        before_der = dict(derivs.items())
        for hook, registry in (("register_state", state), ("register_derivatives", derivs)):
            try:
                getattr(package, hook)(db, registry)
            except Exception as exc:
                problems.append(ContractProblem(
                    label, "-", "-", f"{hook} raised {type(exc).__name__}: {exc}"))
        for d in state.policies.values():
            for k, p in d.items():
                if before_pol.get(k) is not p:
                    policy_owner[k] = label
        for k, v in derivs.items():
            if before_der.get(k) is not v:
                deriv_owner[k] = label
    return state, derivs, policy_owner, deriv_owner, problems


def _shape_problems(label, key, node_list, field, entry_key, entry, entry_owner, role):
    if not isinstance(entry, Field):
        return [ContractProblem(label, key, node_list,
                                f"{role} {entry_key!r} (from package {entry_owner!r}) is a "
                                f"{type(entry).__name__}, expected a Field")]
    out = []
    if entry.node_list is not field.node_list:
        out.append(ContractProblem(label, key, node_list,
                                   f"{role} {entry_key!r} (from package {entry_owner!r}) lives "
                                   f"on node list {entry.node_list.name!r}"))
    if entry.value_shape != field.value_shape:
        out.append(ContractProblem(label, key, node_list,
                                   f"{role} {entry_key!r} (from package {entry_owner!r}) has "
                                   f"value shape {entry.value_shape}, the state field has "
                                   f"{field.value_shape}"))
    return out


def _policy_problems(name, key, policy, label, state, derivs, deriv_owner):
    from .state import IncrementState, PureReplaceState, ReplaceBoundedState, ReplaceState

    kind = type(policy).__name__
    increment = policy if isinstance(policy, IncrementState) else None
    fallback = False
    if increment is None and isinstance(policy, (ReplaceState, ReplaceBoundedState)):
        increment = getattr(policy, "_increment_policy", None)
        fallback = increment is not None
    replace = isinstance(policy, PureReplaceState)
    if increment is None and not replace:
        return []  # a package-specific policy: only its dependencies can be checked

    _, nl = state.split_key(key)
    if nl == WILDCARD:
        return [ContractProblem(label, key, nl,
                                f"{kind} updates one Field at a time but is attached to the "
                                f"wildcard key; enrol the FieldList with it (it is cloned per "
                                f"field) instead of add_policy({key!r}, ...)")]
    field = state.get(key)
    if not isinstance(field, Field):
        return [ContractProblem(label, key, nl,
                                f"{kind} is attached to a {type(field).__name__}, expected a "
                                f"Field")]
    out = []
    if increment is not None:
        dkeys = increment.derivative_keys(key, derivs)
        why = (f"{kind} falls back to an increment when state.time_advance_only is set "
               f"(CheapSynchronousRK2 predictor)" if fallback else kind)
        if not dkeys:
            on_nl = [k for k in derivs.keys() if k.endswith(KEY_SEPARATOR + nl)]
        if not dkeys and increment.wildcard_derivs:
            # Spheral's rule: the field is left as it is on this node list; legal, but most
            # often a derivative that was meant to be enrolled, so say so once, here
            import warnings

            from .errors import SpheralWarning

            warnings.warn(SpheralWarning(
                f"package {label!r}, key {key!r}, node list {nl!r}: {why} (wildcard) has no "
                f"derivative named '{INCREMENT_PREFIX}{name}...' on {nl!r}, so it leaves the "
                f"field as it is there (derivatives on {nl!r}: {on_nl or 'none'})"),
                stacklevel=2)
        elif not dkeys:
            out.append(ContractProblem(
                label, key, nl,
                f"{why} needs a derivative named '{INCREMENT_PREFIX}{name}...' on node list "
                f"{nl!r}, and no package enrols one (derivatives on {nl!r}: "
                f"{on_nl or 'none'})"))
        elif len(dkeys) > 1 and not increment.wildcard_derivs:
            owners = ", ".join(f"{k!r} from {deriv_owner.get(k, '?')!r}" for k in dkeys)
            out.append(ContractProblem(
                label, key, nl,
                f"{why} has wildcard_derivs=False but {len(dkeys)} derivatives match: "
                f"{owners}; the velocity-like fields several packages drive need "
                f"wildcard_derivs=True"))
        for dkey in dkeys:
            out += _shape_problems(label, key, nl, field, dkey, derivs[dkey],
                                   deriv_owner.get(dkey, "?"), "derivative")
    if replace:
        rkey = policy.replacement_key(key)
        if rkey not in derivs:
            out.append(ContractProblem(
                label, key, nl,
                f"{kind} needs the replacement field {rkey!r} in the StateDerivatives, and no "
                f"package enrols it"))
        else:
            out += _shape_problems(label, key, nl, field, rkey, derivs[rkey],
                                   deriv_owner.get(rkey, "?"), "replacement")
    return out


def _dependency_problems(policies, state, policy_owner):
    registered = {state.split_key(k)[0] for k in state.keys()}
    out = []
    for name, d in sorted(policies.items()):
        for key, policy in sorted(d.items()):
            for dep in policy.dependencies:
                if dep in policies:
                    continue
                label = policy_owner.get(key, "?")
                _, nl = state.split_key(key)
                if dep in registered:
                    msg = (f"{type(policy).__name__} depends on {dep!r}, which is registered "
                           f"but controlled by no policy, so the dependency orders nothing")
                else:
                    close = difflib.get_close_matches(dep, sorted(registered), n=3)
                    hint = f" (did you mean {close}?)" if close else ""
                    msg = (f"{type(policy).__name__} depends on {dep!r}, which is not a "
                           f"registered field name{hint}")
                out.append(ContractProblem(label, key, nl, msg))
    return out


def _cycle_problems(policies, policy_owner):
    """One problem per elementary cycle found by depth-first search over field names."""
    graph = {name: sorted({dep for p in d.values() for dep in p.dependencies
                           if dep != name and dep in policies})
             for name, d in policies.items()}
    out, seen_cycles = [], set()
    colour = dict.fromkeys(graph, 0)  # 0 unvisited, 1 on the stack, 2 done

    def visit(name, path):
        colour[name] = 1
        path.append(name)
        for dep in graph[name]:
            if colour[dep] == 1:
                cycle = path[path.index(dep):]
                canon = frozenset(cycle)
                if canon not in seen_cycles:
                    seen_cycles.add(canon)
                    first_key = sorted(policies[cycle[0]])[0]
                    chain = " -> ".join(repr(n) for n in cycle + [dep])
                    owners = sorted({policy_owner.get(k, "?") for n in cycle
                                     for k in policies[n]})
                    out.append(ContractProblem(
                        policy_owner.get(first_key, "?"), first_key,
                        first_key.rpartition(KEY_SEPARATOR)[2],
                        f"circular update-policy dependency {chain} (policies from "
                        f"{owners}); State.update could never fire them"))
            elif colour[dep] == 0:
                visit(dep, path)
        path.pop()
        colour[name] = 2

    for name in sorted(graph):
        if colour[name] == 0:
            visit(name, [])
    return out


def _dangling_derivative_problems(policies, state, derivs, deriv_owner):
    names = {state.split_key(k)[0] for k in state.keys()} | set(policies)
    out = []
    for dkey in derivs.keys_with_prefix(INCREMENT_PREFIX):
        dname, nl = state.split_key(dkey)
        candidates = [n for n in names if dname.startswith(INCREMENT_PREFIX + n)]
        consumed = any(n + KEY_SEPARATOR + nl in policies.get(n, {})
                       or n + _WILDCARD_SUFFIX in policies.get(n, {})
                       for n in candidates)
        if not consumed:
            out.append(ContractProblem(
                deriv_owner.get(dkey, "?"), dkey, nl or "-",
                f"derivative {dkey!r} is read by no update policy (no policy on "
                f"{sorted(candidates) or 'any field it could increment'} for node list "
                f"{nl!r}), so its contribution would be dropped; some package must enrol that "
                f"field with an IncrementState"))
    return out


def _hook_writes_problems(packages, state):
    out = []
    known = state.field_names()
    for p in packages:
        declared = getattr(p, "hook_writes", None)
        if declared is not None:
            out += [ContractProblem(_label(p), "hook_writes", "*", message)
                    for message in hook_writes_problems(declared, known)]
    return out


def find_problems(package, db):
    """Every contract problem of ``package`` (one package or a sequence) on ``db``.

    Returns
    -------
    list of ContractProblem
    """
    packages = _as_packages(package)
    state, derivs, policy_owner, deriv_owner, problems = _register(packages, db)
    policies = state.policies
    for name, d in sorted(policies.items()):
        for key, policy in sorted(d.items()):
            problems += _policy_problems(name, key, policy, policy_owner.get(key, "?"),
                                         state, derivs, deriv_owner)
    problems += _dependency_problems(policies, state, policy_owner)
    problems += _cycle_problems(policies, policy_owner)
    problems += _dangling_derivative_problems(policies, state, derivs, deriv_owner)
    problems += _hook_writes_problems(packages, state)
    return problems


def check_package(package, db):
    """Raise :class:`~spheral.ContractError` listing every contract problem, if any.

    Parameters
    ----------
    package : spheral.Physics or sequence of spheral.Physics
        Checked together, registered in the given order (as an integrator would). Pass
        every package of an integrator to check cross-package conventions, e.g. a gravity
        package's ``"delta velocity gravity"`` feeding the hydro velocity policy.
    db : spheral.DataBase

    Raises
    ------
    ContractError
        With ``problems``, a list of :class:`ContractProblem`, as attribute.
    """
    packages = _as_packages(package)
    problems = find_problems(packages, db)
    if problems:
        labels = " + ".join(repr(_label(p)) for p in packages)
        err = ContractError(
            f"contract check of {labels} found {len(problems)} problem(s):\n"
            + "\n".join(f"  - {p}" for p in problems))
        err.problems = problems
        raise err
