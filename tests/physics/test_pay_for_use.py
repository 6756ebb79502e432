"""A scene pays only for what it uses: each optional piece, turned off, registers no field
and runs no pass of its own."""

import warnings

import pytest
from lattices import lattice_gas
from packages import NoOpPackage

import spheral as sph
import spheral.physics.hydro.sph as sph_module
from spheral.state import State, StateDerivatives


def _lattice(n=8, dim=2, walls=True, **sph_options):
    return lattice_gas(n, dim, walls=walls, eps=lambda x: 1.0 + 0.1 * x[:, 0], **sph_options)


def _registered(db, packages, integrator="SynchronousRK2", steps=2, **controls):
    integ = getattr(sph.integrators, integrator)(db, packages, dt_min=1e-12, dt_max=1.0,
                                                 **controls)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", sph.SpheralWarning)
        for _ in range(steps):
            integ.step(1.0)
    state, derivs = State(db, integ.packages), StateDerivatives(db, integ.packages)
    return set(state.sorted_keys()), set(derivs.sorted_keys()), integ


class _Counter:
    """Wraps a module function and counts its calls."""

    def __init__(self, monkeypatch, module, name):
        self.calls = 0
        inner = getattr(module, name)

        def counted(*args, **kwargs):
            self.calls += 1
            return inner(*args, **kwargs)

        monkeypatch.setattr(module, name, counted)


@pytest.mark.parametrize("options, state_keys, deriv_keys", [
    ({"xsph": True}, set(), {"XSPH delta vi|gas", "XSPH weight sum|gas"}),
    ({"gradh": True}, {"grad h corrections|gas"}, set()),
    ({"conductivity": 1.0}, set(), {"delta specific thermal energy conduction|gas"}),
    ({"Q": sph.LimitedMonaghanGingoldViscosity()}, {"ArtificialViscosity velocity gradient|gas"},
     set()),
    ({"Q": sph.MonaghanGingoldViscosity(balsara=True)},
     {"ArtificialViscosity velocity gradient|gas"}, set()),
    ({"h_update": "ideal"}, set(), {"mass zeroth moment|gas", "new H|gas", "delta H|gas"}),
    ({"h_update": "integrate"}, set(), {"delta H|gas"}),
    ({"density_update": "sum"}, set(), {"new mass density|gas"}),
    ({"compatible_energy": True}, set(), {"pair-wise accelerations"}),
])
def test_each_piece_registers_its_keys_only_when_on(options, state_keys, deriv_keys):
    # the piece turned off: plain viscosity, fixed H, no grad-h, integrated density,
    # non-compatible energy, no XSPH or conductivity
    off = {"gradh": False, "h_update": "fixed", "density_update": "integrate",
           "compatible_energy": False, "Q": sph.MonaghanGingoldViscosity()}
    s0, d0, _ = _registered(*_one(_lattice(**off)))
    s1, d1, _ = _registered(*_one(_lattice(**{**off, **options})))
    assert s1 - s0 == state_keys and not s0 - s1
    assert d1 - d0 == deriv_keys and not d0 - d1


def _one(db_hydro):
    db, hydro = db_hydro
    return db, [hydro]


def test_conduction_pass_runs_only_with_a_conductivity(monkeypatch):
    counter = _Counter(monkeypatch, sph_module._sph, "conduction")
    _registered(*_one(_lattice()))
    assert counter.calls == 0
    _, _, integ = _registered(*_one(_lattice(conductivity=0.5)), steps=2)
    assert counter.calls == integ.stats["derivative_evaluations"] > 0   # once an evaluation


class _FusedMoments:
    """Counts the density passes that also sum the zeroth moments (SPH.fuse_moments)."""

    def __init__(self, monkeypatch):
        from spheral.physics.hydro import sph as sph_module

        self.calls = 0
        inner = sph_module._sph.density_sum

        def counted(*args, **kwargs):
            self.calls += kwargs.get("moment") is not None
            return inner(*args, **kwargs)

        monkeypatch.setattr(sph_module._sph, "density_sum", counted)


def test_smoothing_scale_pass_runs_only_when_h_evolves(monkeypatch):
    from spheral.physics import smoothing_scale

    nodes = _Counter(monkeypatch, smoothing_scale._smoothing, "smoothing_nodes")
    moments = _Counter(monkeypatch, smoothing_scale._sph, "zeroth_moment_sum")
    fused = _FusedMoments(monkeypatch)
    _registered(*_one(_lattice(h_update="fixed")))
    assert nodes.calls == moments.calls == fused.calls == 0
    _registered(*_one(_lattice(h_update="integrate")))
    assert nodes.calls > 0 and moments.calls == fused.calls == 0    # the rate needs none
    _, _, integ = _registered(*_one(_lattice(h_update="ideal")))
    assert moments.calls + fused.calls > 0


def test_ghost_culling_runs_only_when_asked(monkeypatch):
    import spheral.boundaries as boundaries

    counter = _Counter(monkeypatch, boundaries, "cull_ghost_nodes")
    _, _, integ = _registered(*_one(_lattice()))
    assert counter.calls == 0 and not integ.cull_ghost_nodes
    _, _, integ = _registered(*_one(_lattice()), cull_ghost_nodes=True)
    assert counter.calls == 2          # once per ghost creation, one a step


def test_connectivity_flavours_are_built_only_when_a_package_asks():
    db, hydro = _lattice()
    _registered(db, [hydro])
    assert db.connectivity_options == (False, False, False)
    cm = db.connectivity_map
    assert cm is not None

    class WantsGhostPairs(NoOpPackage):
        requires_ghost_connectivity = True

        def label(self):
            return "WantsGhostPairs"

    db, hydro = _lattice()
    _registered(db, [hydro, WantsGhostPairs()])
    assert db.connectivity_options[0] is True


def test_no_boundaries_no_ghost_work():
    db, hydro = _lattice(walls=False)
    _, _, integ = _registered(db, [hydro])
    assert integ.stats["ghost_updates"] == 0
    assert all(nl.n_ghost == 0 for nl in db.node_lists)
    db, hydro = _lattice()
    _, _, integ = _registered(db, [hydro])
    assert integ.stats["ghost_updates"] > 0


def test_gravity_only_where_a_gravity_package_is_given():
    gravity = pytest.importorskip("spheral_gravity")
    s0, d0, _ = _registered(*_one(_lattice()))
    db, hydro = _lattice()
    s1, d1, _ = _registered(db, [hydro, gravity.ConstantGravity(g=(0.0, -1.0))])
    assert s1 == s0
    assert d1 - d0 == {"delta velocity gravity|gas"}
