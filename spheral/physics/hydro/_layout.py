"""Flat layout of the fluid node lists for the compiled pair loops.

The pair loops see one array per quantity over every fluid node (internal and ghost), in
DataBase order, each list's internal then ghost nodes: the ConnectivityMap's numbering
when every node list is a fluid. Other node lists are cut out and the pair indices
renumbered. With a single fluid node list the flat arrays are the fields' own storage
(no copies).
"""

import numpy as np

from ... import threads as _threads
from ..._kernels import _pair_blocks
from ...errors import PhysicsError
from ...nodes import FluidNodeList

__all__ = ["Layout", "layout_of"]

# node-list ids per flat node, read-only and shared by every Layout of the same list sizes:
# the connectivity map (hence the Layout) is rebuilt every step, the sizes seldom change,
# and np.repeat over every node was a pass per Layout (two Layouts per step)
_LIST_IDS = {}
_LIST_IDS_KEPT = 4


def _list_ids(sizes):
    key = tuple(int(s) for s in sizes)
    ids = _LIST_IDS.get(key)
    if ids is None:
        ids = np.repeat(np.arange(len(key), dtype=np.int64), key)
        ids.setflags(write=False)
        if len(_LIST_IDS) >= _LIST_IDS_KEPT:
            _LIST_IDS.clear()
        _LIST_IDS[key] = ids
    return ids


class Layout:
    """Offsets, node-list ids and pair indices of the fluid nodes for one evaluation.

    ``list_id`` (int64, one per flat node) is read-only and shared between layouts of
    the same node-list sizes.
    """

    def __init__(self, db, cm):
        self.db = db
        self.cm = cm
        self.lists = db.fluid_node_lists
        self.names = tuple(nl.name for nl in self.lists)
        sizes = [nl.num_nodes for nl in self.lists]
        ends = [0]
        for n in sizes:
            ends.append(ends[-1] + n)
        self.offsets = np.array(ends, dtype=np.int64)
        self.n_total = ends[-1]
        self.single = len(self.lists) == 1
        self.list_id = _list_ids(sizes)          # read-only
        self.all_fluid = all(isinstance(nl, FluidNodeList) for nl in db.node_lists)
        self.dim = db.dim
        self._pairs = None           # pairs(), made once for this map
        self._ghost_rows = None
        self._blocks = False         # not yet made (None: the pairs cannot be blocked)
        self._widest = None          # most blocks of one colour
        self._schedule = None        # (thread count, schedule()) of the last call

    def ghost_rows(self):
        """uint8 per flat node, 1 on the ghost rows (made once per layout, read-only): the
        rows the blocked pair passes give no pair sums."""
        if self._ghost_rows is None:
            g = np.zeros(self.n_total, dtype=np.uint8)
            for k, nl in enumerate(self.lists):
                g[self.offsets[k] + nl.n_internal:self.offsets[k + 1]] = 1
            g.setflags(write=False)
            self._ghost_rows = g
        return self._ghost_rows

    def blocks(self):
        """The pair blocks of the threaded passes (``spheral._kernels._pair_blocks``), made
        once per layout; None when the pairs cannot be blocked (ghost-ghost pairs) or are
        fewer than two threads' worth (``2 * spheral.threads.PAIRS_PER_THREAD``), and the
        passes then take one pass over every pair, as before threads."""
        if self._blocks is False:
            pi, pj = self.pairs()
            b = None
            # a problem too small for two threads never runs on more than one: it keeps
            # the single pass (and its bits), whatever the thread count
            if pi.shape[0] >= 2 * _threads.PAIRS_PER_THREAD:
                b = _pair_blocks.pair_blocks(pi, pj, self.ghost_rows(),
                                             min_rows=_pair_blocks.MIN_ROWS,
                                             nthreads=_threads.get_num_threads())
            if b is not None:
                b.setflags(write=False)
            self._blocks = b
        return self._blocks

    def schedule(self):
        """``dict(blocks=..., ghost_rows=..., nthreads=...)`` for a pair pass: the blocks
        (None, unblocked, when there are none), this layout's ghost rows and the threads
        (``spheral.threads.threads_for``, asked at each call)."""
        want = _threads._n
        cached = self._schedule
        if cached is not None and cached[0] == want and want is not None:
            return cached[1]
        b = self.blocks()
        if b is None:
            sched = _threads._UNBLOCKED
        else:
            if self._widest is None:
                self._widest = _pair_blocks.widest_phase(b)
            sched = {"blocks": b, "ghost_rows": self.ghost_rows(),
                     "nthreads": _threads.threads_for(len(self.pairs()[0]), self._widest)}
        # kept while the thread count stays what it was (a pass reads it, never writes)
        self._schedule = (_threads._n, sched)
        return sched

    def pairs(self):
        """``(i, j)`` int64 C-contiguous flat indices of the fluid-fluid pairs (made once
        per layout; not to be written)."""
        if self._pairs is None:
            self._pairs = self._make_pairs()
        return self._pairs

    def _make_pairs(self):
        cm = self.cm
        if cm is None:
            raise PhysicsError("the hydro package needs db.connectivity_map; build it with "
                               "db.update_connectivity_map() (integrators do this)")
        pi, pj = cm.pairs()
        pi = np.ascontiguousarray(pi, dtype=np.int64)
        pj = np.ascontiguousarray(pj, dtype=np.int64)
        cm_off = np.asarray(cm.offsets, dtype=np.int64)
        if self.all_fluid:
            if cm_off[-1] != self.n_total:
                raise PhysicsError(
                    f"connectivity map numbers {int(cm_off[-1])} nodes but the fluid node lists "
                    f"hold {self.n_total} (internal + ghost); rebuild it after ghosts change")
            return pi, pj
        # renumber: cm flat index -> fluid flat index (-1 for non-fluid nodes)
        remap = np.full(int(cm_off[-1]), -1, dtype=np.int64)
        k = 0
        for li, nl in enumerate(self.db.node_lists):
            if isinstance(nl, FluidNodeList):
                remap[cm_off[li]:cm_off[li + 1]] = np.arange(self.offsets[k], self.offsets[k + 1])
                k += 1
        fi, fj = remap[pi], remap[pj]
        keep = (fi >= 0) & (fj >= 0)
        return np.ascontiguousarray(fi[keep]), np.ascontiguousarray(fj[keep])

    def gather_fields(self, fields):
        """Flat C-contiguous array of the fields' ``all_values`` (a view for one list)."""
        if self.single:
            return fields[0].all_values
        return np.concatenate([f.all_values for f in fields])

    def gather(self, name):
        return self.gather_fields([nl.fields[name] for nl in self.lists])

    def scatter(self, flat, fields, internal_only=False):
        """Copy flat values back into ``fields`` (skipped when ``flat`` is their storage)."""
        for k, f in enumerate(fields):
            # a full copy claims the field (no pending zero is filled first)
            dst = f.all_values if internal_only else f.overwrite()
            if dst is flat or (self.single and np.shares_memory(dst, flat)):
                continue
            s = self.offsets[k]
            n = f.node_list.n_internal if internal_only else f.node_list.num_nodes
            # flat tensors may come as (n, D*D) rows for (n, D, D) fields
            dst[:n] = flat[s:s + n].reshape(dst[:n].shape)

    def segments(self):
        """``(k, node_list, start, n_internal)`` for each fluid node list."""
        for k, nl in enumerate(self.lists):
            yield k, nl, int(self.offsets[k]), nl.n_internal


# the last layouts, shared by the packages that number the same map (the hydro and
# smoothing-scale passes of one step): (map, database, sizes, Layout). Two are kept (two
# problems stepped in turn), not more: a layout holds its map, whose pairs are large.
_LAYOUTS = []
_LAYOUTS_KEPT = 2


def layout_of(db, cm):
    """The Layout of ``db`` for ``cm``, shared while the map, the database and the node
    counts are the same (every package numbering that map gets the same object)."""
    sizes = tuple(nl.num_nodes for nl in db.fluid_node_lists)
    for entry in _LAYOUTS:
        if entry[0] is cm and entry[1] is db and entry[2] == sizes:
            return entry[3]
    lay = Layout(db, cm)
    if len(_LAYOUTS) >= _LAYOUTS_KEPT:
        del _LAYOUTS[0]
    _LAYOUTS.append((cm, db, sizes, lay))
    return lay
