"""SPH's dt votes in restart files: each vote stored at the node that cast it.

The votes of the last derivative evaluation (one per kind: Courant, viscous Courant,
velocity divergence, acceleration) are read by integrators that select dt before their
first evaluation of a step, so a restart needs them to continue bit for bit. Stored as one
``(n_internal, kinds)`` Field per node list, inf except at the voting node, they gather
and divide with the nodes (``spheral.io.gather_restart``, ``scatter_restart``).
"""

import numpy as np

from ...field import Field

__all__ = ["VOTES", "as_fields", "from_values"]

#: the name of the restart field of the votes (``"<node list> dt votes"`` entries)
VOTES = "dt votes"


def as_fields(votes, where, offsets, names, node_list_of):
    """``{"<list> dt votes": Field}``: the votes ``(votes, where, offsets, names)`` of an
    evaluation at their nodes (``where``: flat indices, ``offsets`` of each node list in
    that numbering); ``node_list_of(name)`` gives the NodeList."""
    out = {}
    for li, name in enumerate(names):
        nl = node_list_of(name)
        f = Field(VOTES, nl, (votes.size,), np.inf)
        for k in ((where >= offsets[li]) & (where < offsets[li] + nl.n_internal)).nonzero()[0]:
            f.values[where[k] - offsets[li], k] = votes[k]
        out[f"{name} {VOTES}"] = f
    return out


def from_values(values, names, kinds):
    """The votes ``(votes, where, offsets, names)`` back from the stored fields: the
    smallest vote of each kind over this rank's nodes, the first node of the first node
    list on a tie (as the pass finds it); inf where another rank's node cast it, so the
    global minimum over the ranks is the whole problem's."""
    at = [np.asarray(values[f"{name} {VOTES}"], dtype=np.float64) for name in names]
    offsets = np.zeros(len(names) + 1, dtype=np.int64)
    np.cumsum([a.shape[0] for a in at], out=offsets[1:])
    votes, where = np.full(kinds, np.inf), np.full(kinds, -1, dtype=np.int64)
    for li, a in enumerate(at):
        for k in range(kinds):
            if a.shape[0] and a[:, k].min() < votes[k]:
                i = int(np.argmin(a[:, k]))
                votes[k], where[k] = a[i, k], offsets[li] + i
    return votes, where, offsets, tuple(names)
