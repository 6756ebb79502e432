"""Ghost culling in the integrators (Spheral's ``cullGhostNodes``): the same results bit
for bit with fewer ghosts, and no culling where it is not allowed."""

import numpy as np
import pytest

from spheral.scenes.noh import Noh

from _sph_helpers import HAVE_BOUNDARIES, HAVE_NEIGHBORS

pytestmark = pytest.mark.skipif(not (HAVE_BOUNDARIES and HAVE_NEIGHBORS),
                                reason="needs spheral.boundaries and spheral.neighbors")


def _run(cull, integrator, steps=12, controls=None):
    problem = Noh(geometry="spherical", n=8, integrator=integrator).build()
    integ = problem.integrator
    integ.cull_ghost_nodes = cull
    for name, value in (controls or {}).items():
        setattr(integ, name, value)
    nodes = problem.db.node_lists[0]
    ghosts = []
    for _ in range(steps):
        integ.step(problem.goal_time)
        ghosts.append(nodes.n_ghost)
    state = np.concatenate([nodes.position.values.ravel(), nodes.velocity.values.ravel(),
                            nodes.mass_density[:], nodes.specific_thermal_energy[:],
                            nodes.H.values.ravel()])
    return state, ghosts, integ


@pytest.mark.parametrize("integrator, controls", [
    ("CheapSynchronousRK2", None), ("SynchronousRK2", None),
    ("SynchronousRK2", {"rigorous_boundaries": True}),        # culled at every refresh
    ("SynchronousRK2", {"update_boundary_frequency": 3})])    # culled ghosts kept 3 steps
def test_culled_ghosts_give_the_same_run_bit_for_bit(integrator, controls):
    """Octant with three walls (edge and corner ghosts): culling drops most ghosts and
    changes nothing else."""
    full, ghosts_full, _ = _run(False, integrator, controls=controls)
    culled, ghosts_culled, integ = _run(True, integrator, controls=controls)
    assert np.array_equal(full, culled)
    assert all(c <= f for c, f in zip(ghosts_culled, ghosts_full))
    assert ghosts_culled[-1] < 0.8 * ghosts_full[-1]      # 470 of 669 at step 12
    # the kept ghosts are exactly those in a pair with an internal node and their sources
    db = integ.db
    nodes = db.node_lists[0]
    i, j = db.connectivity_map.pairs()
    needed = set(j[j >= nodes.n_internal].tolist())
    for b in reversed(integ.boundaries):        # corner ghosts are images of ghosts
        g, c = b.ghost_nodes(nodes), b.control_nodes(nodes)
        needed |= {k for k in c[np.isin(g, list(needed))].tolist() if k >= nodes.n_internal}
    assert set(range(nodes.n_internal, nodes.num_nodes)) == needed


def test_no_culling_when_ghost_connectivity_is_needed():
    """A package that needs the ghosts' own neighbours keeps every ghost (as in Spheral)."""
    problem = Noh(geometry="spherical", n=8).build()
    integ = problem.integrator
    hydro = next(p for p in integ.packages if p.label() == "SPH")
    _, ghosts_full, _ = _run(False, "CheapSynchronousRK2", steps=1)
    _, ghosts_culled, _ = _run(True, "CheapSynchronousRK2", steps=1)
    assert ghosts_culled[0] < ghosts_full[0]
    integ.cull_ghost_nodes = True
    hydro.requires_ghost_connectivity = True
    integ.step(problem.goal_time)
    assert problem.db.node_lists[0].n_ghost == ghosts_full[0]


def test_cull_ghost_nodes_is_a_validated_time_control():
    from spheral.errors import ValidationError

    problem = Noh(geometry="planar", n=20).build()
    integ = problem.integrator
    assert integ.dump_state()["cull_ghost_nodes"] is False
    integ.cull_ghost_nodes = True
    assert integ.dump_state()["cull_ghost_nodes"] is True
    with pytest.raises(ValidationError, match="cull_ghost_nodes"):
        integ.cull_ghost_nodes = "yes"


class _NoGhosts:
    """A boundary with the integrators' protocol but not derived from spheral.Boundary."""

    def set_ghost_nodes(self, db):
        pass

    def update_ghost_nodes(self, db):
        pass

    def apply_ghost_boundary(self, field):
        pass

    def finalize_ghost_boundary(self):
        pass

    def set_violation_nodes(self, db):
        pass

    def enforce_boundary(self, state):
        pass


def test_no_culling_with_a_boundary_that_does_not_allow_it():
    _, ghosts_full, _ = _run(False, "CheapSynchronousRK2", steps=1)
    problem = Noh(geometry="spherical", n=8).build()
    integ = problem.integrator
    integ.cull_ghost_nodes = True
    hydro = next(p for p in integ.packages if p.label() == "SPH")
    hydro.append_boundary(_NoGhosts())
    integ.step(problem.goal_time)
    assert problem.db.node_lists[0].n_ghost == ghosts_full[0]
