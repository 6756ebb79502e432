"""The image pairs of the ghost pairs, for the compatible-energy split (see
``SPH._unpaired_ghost_pairs``): which ghost pairs (i, g) have their boundary image pair
(c, g') in the pair list. Matched once per layout."""

import numpy as np

from ..._kernels import _ghost_pairs
from ...boundaries._plan import ghost_plan
from ...boundaries.distributed import DistributedBoundary
from ...field_names import HydroFieldNames as HFN

__all__ = ["ghost_sets", "image_pairs", "unpaired"]


def image_pairs(pi, pj, sets):
    """``(flags, candidates)`` for the pairs ``pi, pj`` of a layout whose
    :func:`ghost_sets` are ``sets``.

    ``flags`` (read-only int8 per pair) is 1 on every ghost pair; ``candidates`` is
    ``(k, i, g, c, g')`` for the ghost pairs k = (i, g) whose image pair (c, g') is in
    the pair list, or None. The matching is one compiled pass over the pairs and the
    ghosts (``spheral._kernels._ghost_pairs.image_pairs``).
    """
    flags = np.empty(pi.shape[0], dtype=np.int8)
    cand = _ghost_pairs.image_pairs(pi, pj, *sets, flags)
    flags.setflags(write=False)
    return flags, (cand if cand[0].size else None)


def ghost_sets(lay, boundaries):
    """``(internal, root, walls)`` over the layout's flat numbering: 1 (uint8) for the
    internal nodes, the internal node each node images (itself when internal), and the
    bit mask of the boundaries it images through (0 for internal nodes).

    Boundaries are applied in order, so a later one images earlier ghosts (ghosts of
    ghosts at edges and corners). Boundary sets are bit masks of an int64: with more
    than 62 boundaries no ghost gets a set, and every ghost pair takes the local split.
    """
    n = lay.n_total
    internal = np.zeros(n, dtype=np.uint8)
    for k, nl, s, ni in lay.segments():
        internal[s:s + ni] = 1
    root = np.arange(n, dtype=np.int64)
    walls = np.zeros(n, dtype=np.int64)
    for bi, bnd in enumerate(boundaries if len(boundaries) <= 62 else ()):
        if isinstance(bnd, DistributedBoundary):
            _received(lay, boundaries, bnd, internal, walls)
            continue
        for _, nl, s, ni in lay.segments():
            if nl not in getattr(bnd, "node_lists", ()):
                continue
            gs = np.asarray(bnd.ghost_nodes(nl), dtype=np.int64) + s
            cs = np.asarray(bnd.control_nodes(nl), dtype=np.int64) + s
            root[gs] = root[cs]
            walls[gs] = walls[cs] | (1 << bi)
    return internal, root, walls


def _received(lay, boundaries, bnd, internal, walls):
    # another rank's rows: its internal nodes are internal nodes of the whole problem (the
    # owning rank has the mirror pair: the symmetric split); its ghosts of walls keep the
    # walls they image through, in this package's numbering of the boundaries (-1 where
    # one of those is not this package's), and themselves as root (their control is on
    # the other rank), for the matching in received_pair_flags
    index = {id(b): k for k, b in enumerate(boundaries)}
    bits = [index.get(id(b), -1) for b in bnd.physical_boundaries]
    for _, nl, s, _ in lay.segments():
        g = bnd.ghost_nodes(nl) + s
        masks = bnd.ghost_walls(nl)
        internal[g[masks == 0]] = 1
        out = np.zeros(masks.size, dtype=np.int64)
        bad = masks < 0
        for k, j in enumerate(bits):
            has = (masks > 0) & ((masks >> k) & 1).astype(bool)
            if j < 0:
                bad |= has
            else:
                out[has] |= np.int64(1) << j
        out[bad] = -1
        walls[g[masks != 0]] = out[masks != 0]


def received_pair_flags(sets, pi, pj):
    """``(pairs, flags)`` of the pairs (i, g) with g a wall ghost another rank sent:
    local (1) unless i has a ghost of its own through the same walls. That ghost g' makes
    the image pair (c, g') on the other rank (it is sent there when in reach), and the pair
    list there holds it exactly when this one holds (i, g): reflections keep the
    separation and swap the two smoothing scales. Otherwise the split is local, as the
    whole problem's matching would find it. None when there is no such pair."""
    internal, root, walls = sets
    n = root.size
    own = root != np.arange(n)
    foreign = (internal == 0) & ~own
    k = foreign[pj].nonzero()[0]
    if k.size == 0:
        return None
    local = own.nonzero()[0]
    have = root[local] + 1j * walls[local].astype(np.float64)
    want = pi[k] + 1j * walls[pj[k]].astype(np.float64)
    flags = np.where((walls[pj[k]] >= 0) & np.isin(want, have), 0, 1).astype(np.int8)
    return k, flags


def unpaired(scratch, boundaries, db, lay, pi, pj):
    """Flag the ghost pairs without an exact image pair (local energy accounting).

    A pair (i, g) whose ghost g images internal node c through a set of boundaries
    (one wall, or several for the ghosts of ghosts at edges and corners) has the image
    pair (c, g') with g' the ghost of i through the same set: both together conserve
    energy with the symmetric split (Spheral's), and only that split is Galilean
    invariant -- a local split at a periodic seam feeds the work of the full pressure
    into single nodes. Boundaries build their ghost bands from each node's own h, so
    where h varies the image pair can be missing: those pairs are flagged, and the
    policy gives node i the work done on it, which is exact for any ghost set. An image
    pair counts only if it is in the pair list with the same separation (relative
    1e-10), which also guards the matching by boundary set (exact for perpendicular
    walls and periodic pairs, whose images commute). With more than 62 boundaries every
    ghost pair takes the local split.
    """
    if not any(nl.n_ghost for nl in lay.lists):
        # no ghost pairs: one read-only zero array kept for this pair count
        flags = scratch.get("no local pairs")
        if flags is None or flags.shape[0] != pi.shape[0]:
            flags = np.zeros(pi.shape[0], dtype=np.int8)
            flags.setflags(write=False)
            scratch["no local pairs"] = flags
        return flags
    # The matching of image pairs depends only on the pairs and the ghost sets, which
    # are those of the layout (a new connectivity map makes a new layout): it is done
    # once per layout, and each evaluation checks only the separations of the
    # candidate pairs at the current positions.
    key = (lay, pi, pj)
    walls = tuple(id(b) for b in boundaries)
    cached = scratch.get("ghost pairs")
    if (cached is None or cached[1] != walls
            or any(a is not b for a, b in zip(cached[0], key))):
        # the ghost sets depend only on the boundaries' node sets: kept with the ghost
        # plan, which lives while those stay the same
        plan = ghost_plan(db, boundaries)
        sets = scratch.get("ghost sets")
        if (plan is None or sets is None or sets[0] is not plan
                or sets[1] != (walls, lay.n_total)):
            sets = (plan, (walls, lay.n_total), ghost_sets(lay, boundaries))
            scratch["ghost sets"] = sets
        cached = scratch["ghost pairs"] = ((key, walls)
                                            + image_pairs(pi, pj, sets[2])
                                            + (received_pair_flags(sets[2], pi, pj)
                                               if boundaries and boundaries[-1].__class__
                                               is DistributedBoundary else None,))
    base, cand, received = cached[2:]
    if cand is None and received is None:
        return base
    flags = np.empty_like(base)
    if cand is None:
        flags[...] = base
    else:
        _ghost_pairs.ghost_pair_flags(base, *cand,
                                      np.ascontiguousarray(lay.gather(HFN.position)), flags)
    if received is not None:
        flags[received[0]] = received[1]
    return flags
