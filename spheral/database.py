"""DataBase: the ordered set of node lists a problem evolves, and its connectivity map."""

import numpy as np

from .errors import FieldError, ValidationError
from .field import FieldList
from .nodes import FluidNodeList, NodeList

__all__ = ["DataBase"]


class DataBase:
    """Aggregate node lists and own the current connectivity map.

    Parameters
    ----------
    node_lists : sequence of NodeList
        Node lists in execution order; names must be unique and dimensions equal.

    Attributes
    ----------
    connectivity_map : ConnectivityMap or None
        Built by :meth:`update_connectivity_map` (normally by the integrator, and only when
        some package needs it); ``None`` until then.
    """

    def __init__(self, node_lists=()):
        node_lists = list(node_lists)
        names = set()
        dims = set()
        for nl in node_lists:
            if not isinstance(nl, NodeList):
                raise ValidationError(f"DataBase takes NodeList objects, got {type(nl).__name__}")
            if nl.name in names:
                raise ValidationError(f"DataBase: node list name {nl.name!r} appears twice")
            names.add(nl.name)
            dims.add(nl.dim)
        if len(dims) > 1:
            raise ValidationError(
                f"DataBase: node lists have different dimensions "
                f"{ {nl.name: nl.dim for nl in node_lists} }"
            )
        self._node_lists = node_lists
        self._set_lists()
        self.connectivity_map = None
        self.connectivity_options = None

    def _set_lists(self):
        # the tuples the properties hand out, made when the node lists change
        self._lists = tuple(self._node_lists)
        self._fluid = tuple(nl for nl in self._lists if isinstance(nl, FluidNodeList))

    @property
    def node_lists(self):
        return self._lists

    @property
    def fluid_node_lists(self):
        return self._fluid

    @property
    def dim(self):
        return self._node_lists[0].dim if self._node_lists else None

    @property
    def num_node_lists(self):
        return len(self._node_lists)

    @property
    def n_internal(self):
        """Total internal nodes over all node lists."""
        return sum(nl.n_internal for nl in self._node_lists)

    def append_node_list(self, nl):
        DataBase(self._node_lists + [nl])  # validates
        self._node_lists.append(nl)
        self._set_lists()
        self.connectivity_map = None

    def node_list(self, name):
        for nl in self._node_lists:
            if nl.name == name:
                return nl
        raise ValidationError(
            f"DataBase has no node list {name!r}; it has {[nl.name for nl in self._node_lists]}"
        )

    def index(self, node_list):
        """Position of ``node_list`` (object or name) in :attr:`node_lists`."""
        for i, nl in enumerate(self._node_lists):
            if nl is node_list or nl.name == node_list:
                return i
        raise ValidationError(f"node list {getattr(node_list, 'name', node_list)!r} is not in this DataBase")

    def field_list(self, name, fluid_only=False):
        """FieldList of the node-list-owned field ``name`` over every node list that has it."""
        lists = self.fluid_node_lists if fluid_only else self._node_lists
        fields = [nl.fields[name] for nl in lists if name in nl.fields]
        if not fields:
            raise FieldError(f"no node list in this DataBase owns a field {name!r}")
        return FieldList(fields)

    def update_connectivity_map(self, ghost=False, overlap=False, intersection=False):
        """Rebuild :attr:`connectivity_map` from current positions and H.

        Parameters
        ----------
        ghost : bool
            Also build the neighbours of ghost nodes.
        overlap : bool
            Use enlarged (doubled) kernel extents, for packages that need overlap connectivity.
        intersection : bool
            Also compute intersection connectivity (pairs sharing a neighbour).
        """
        from .neighbors import ConnectivityMap

        self.connectivity_map = ConnectivityMap.build(
            self, ghost=ghost, overlap=overlap, intersection=intersection
        )
        self.connectivity_options = (bool(ghost), bool(overlap), bool(intersection))
        return self.connectivity_map

    def __repr__(self):
        return f"DataBase({[nl.name for nl in self._node_lists]})"
