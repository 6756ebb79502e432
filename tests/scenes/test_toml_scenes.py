"""TOML scene files: both forms, and errors that name file, line/key and allowed values."""

import textwrap
from pathlib import Path

import numpy as np
import pytest

import spheral as sph
import spheral.plugins as plugins
from spheral import scenes
from spheral.controller import Controller
from spheral.scenes.toml import load_file, load_text

from oscillator import Oscillator


def write(tmp_path, text, name="scene.toml"):
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return str(path)


@pytest.fixture
def oscillator_physics():
    plugins.register("spheral.physics", "test-oscillator", Oscillator, override=True)
    yield Oscillator
    plugins.unregister("spheral.physics", "test-oscillator")


# -- form A: a named scene with options ----------------------------------------------------

def test_named_scene_with_options(tmp_path, oscillator_scene):
    path = write(tmp_path, """
        scene = "oscillator"
        goal_time = 0.2
        [options]
        n = 4
        omega = 3.0
        [output]
        plot = false
        restart_every = 7
    """)
    s = scenes.load(path)
    assert s.name == "oscillator" and s.params["n"] == 4 and s.params["omega"] == 3.0
    assert dict((o.name, o.default) for o in s.options)["n"] == 4  # file values as defaults
    p = s.build()
    assert p.goal_time == 0.2
    assert p.db.node_lists[0].n_internal == 4
    assert p.outputs == {"plot": False, "restart_every": 7}
    assert p.info["scene_file"] == path


def test_keyword_options_override_the_file(tmp_path, oscillator_scene):
    path = write(tmp_path, """
        scene = "oscillator"
        [options]
        n = 4
    """)
    assert scenes.load(path, n="9").params["n"] == 9


def test_spec_rebuilds_the_scene(tmp_path, oscillator_scene):
    path = write(tmp_path, """
        scene = "oscillator"
        [options]
        n = 3
    """)
    spec = scenes.load(path, omega=5.0).spec()
    assert spec["kind"] == "toml" and spec["path"] == path and spec["options"] == {"omega": 5.0}
    again = load_text(spec["text"], spec["path"], **spec["options"])
    assert again.params == scenes.load(path, omega=5.0).params


# -- errors ---------------------------------------------------------------------------------

def test_bad_toml_names_file_and_line(tmp_path):
    path = write(tmp_path, """
        scene = "oscillator"
        [options
        n = 4
    """)
    with pytest.raises(sph.SceneError, match=rf"{path}: invalid TOML: .*line 3"):
        load_file(path)


def test_unknown_top_level_key(tmp_path, oscillator_scene):
    path = write(tmp_path, """
        scene = "oscillator"
        goal_tme = 0.3
    """)
    with pytest.raises(sph.SceneError) as err:
        load_file(path)
    msg = str(err.value)
    assert msg.startswith(f"{path}, line 3: top level: unknown key 'goal_tme'")
    assert "allowed keys: ['scene', 'description', 'goal_time', 'options', 'output']" in msg


def test_unknown_option_lists_the_scene_options(tmp_path, oscillator_scene):
    path = write(tmp_path, """
        scene = "oscillator"
        [options]
        n = 4
        omgea = 2.0
    """)
    with pytest.raises(sph.SceneError, match=r"line 5: options: unknown key 'omgea'; allowed "
                                             r"keys: \['n', 'omega', 'cfl', 'integrator', "
                                             r"'goal_time', 'dim'\]"):
        load_file(path)


def test_bad_option_value(tmp_path, oscillator_scene):
    path = write(tmp_path, """
        scene = "oscillator"
        [options]
        dim = 4
    """)
    with pytest.raises(sph.SceneError, match=r"line 4: options: .*option 'dim' must be one of "
                                             r"\[1, 2, 3\], got 4"):
        load_file(path)


def test_unknown_scene(tmp_path, oscillator_scene):
    path = write(tmp_path, 'scene = "oscilator"\n')
    with pytest.raises(sph.SceneError, match=r"line 1: scene: unknown scene 'oscilator'; "
                                             r"available scenes: .*'oscillator'"):
        load_file(path)


def test_unknown_output_key(tmp_path, oscillator_scene):
    path = write(tmp_path, """
        scene = "oscillator"
        [output]
        plots = true
    """)
    with pytest.raises(sph.SceneError, match=r"line 4: output: unknown key 'plots'; allowed "
                                             r"keys: \['plot', 'restart_every', 'snapshot_every'\]"):
        load_file(path).build()


def test_missing_file(tmp_path):
    with pytest.raises(sph.SceneError, match="cannot read scene file"):
        load_file(str(tmp_path / "none.toml"))


# -- form B: the whole problem in the file -----------------------------------------------

DECLARED = """
    name = "free balls"
    dimension = 1
    goal_time = 0.3

    [integrator]
    type = "SynchronousRK2"
    dt_max = 0.05

    [[node_lists]]
    name = "balls"
    type = "NodeList"
    n_per_h = 2.0
    lattice = { n = 10, xmin = [0.0], xmax = [1.0] }
    [node_lists.initial]
    mass = 2.0
    velocity = [0.5]
    [[node_lists.regions]]
    xmin = [0.5]
    velocity = [-0.25]

    [[packages]]
    type = "test-oscillator"
    omega = 2.0
    cfl = 0.05
"""


def test_declared_problem_builds_and_runs(tmp_path, oscillator_physics):
    path = write(tmp_path, DECLARED)
    s = scenes.load(path)
    assert s.name == "free balls"
    p = s.build()
    nl = p.db.node_lists[0]
    assert type(nl) is sph.NodeList and nl.n_internal == 10
    np.testing.assert_allclose(nl.position.values[:, 0], (np.arange(10) + 0.5) / 10)
    np.testing.assert_array_equal(nl.mass.values, np.full(10, 2.0))
    np.testing.assert_array_equal(nl.velocity.values[:, 0], [0.5] * 5 + [-0.25] * 5)
    np.testing.assert_allclose(nl.H.values[:, 0, 0], 1.0 / (2.0 * 0.1))
    integ = p.integrator
    assert type(integ).__name__ == "SynchronousRK2" and integ.dt_max == 0.05
    assert [type(q).__name__ for q in integ.packages] == ["Oscillator"]
    assert integ.packages[0].omega == 2.0 and integ.packages[0].db is p.db
    c = Controller(integ, progress=False, print_stats=False)
    c.advance(p.goal_time)
    assert c.time == pytest.approx(0.3)


def test_integrator_option_overrides_the_file(tmp_path, oscillator_physics):
    path = write(tmp_path, DECLARED)
    p = scenes.load(path, integrator="ForwardEuler").build()
    assert type(p.integrator).__name__ == "ForwardEuler"


def test_fluid_masses_and_pressure(tmp_path, oscillator_physics):
    path = write(tmp_path, """
        dimension = 2
        goal_time = 0.1
        [[node_lists]]
        name = "gas"
        eos = { type = "GammaLawGas", gamma = 1.4 }
        lattice = { n = [4, 2], xmin = [0.0, 0.0], xmax = [2.0, 1.0] }
        [node_lists.initial]
        "mass density" = 1.0
        "specific thermal energy" = 2.5
        [[node_lists.regions]]
        center = [2.0, 0.0]
        radius = 0.8
        "mass density" = 0.125
        pressure = 0.1
        [[packages]]
        type = "test-oscillator"
    """)
    nl = scenes.load(path).build().db.node_lists[0]
    assert type(nl) is sph.FluidNodeList and nl.n_internal == 8
    x = nl.position.values
    inside = np.sum((x - [2.0, 0.0]) ** 2, axis=1) <= 0.64
    assert inside.sum() == 3
    rho = np.where(inside, 0.125, 1.0)
    np.testing.assert_array_equal(nl.mass_density.values, rho)
    np.testing.assert_allclose(nl.mass.values, rho * 0.5 * 0.5)
    eps = np.where(inside, 0.1 / (0.4 * 0.125), 2.5)
    np.testing.assert_allclose(nl.specific_thermal_energy.values, eps, rtol=1e-14)


@pytest.mark.parametrize("snippet, match", [
    ("[[node_lists]]\nname = 'balls'\ntype = 'NodeList'\nlattic = 1\n",
     r"line 6: node_lists\[0\]: unknown key 'lattic'; allowed keys: \['name', 'type', 'eos'"),
    ("[[node_lists]]\nname = 'balls'\ntype = 'Solid'\n",
     r"line 5: node_lists\[0\]: unknown type 'Solid'; allowed: \['FluidNodeList', 'NodeList'\]"),
    ("[[node_lists]]\nname = 'g'\nlattice = { n = 3, xmin = [0.0], xmax = [1.0] }\n"
     "eos = { type = 'IdealGas' }\n",
     r"node_lists\[0\].eos: unknown type 'IdealGas'; allowed: \[.*'GammaLawGas'"),
    ("[[node_lists]]\nname = 'g'\nlattice = { n = 3, xmin = [0.0, 1.0], xmax = [1.0] }\n",
     r"node_lists\[0\].lattice: 'xmin' must be a list of 1 number\(s\)"),
    ("[[node_lists]]\nname = 'g'\nlattice = { n = 3, xmin = [0.0], xmax = [1.0] }\n"
     "[node_lists.initial]\ndensity = 1.0\n",
     r"node_lists\[0\].initial: unknown key 'density'; allowed keys: \['mass', 'mass density'"),
])
def test_node_list_errors(tmp_path, oscillator_physics, snippet, match):
    path = write(tmp_path, "dimension = 1\ngoal_time = 1.0\n" + snippet
                 + "[[packages]]\ntype = 'test-oscillator'\n")
    with pytest.raises(sph.SceneError, match=match):
        scenes.load(path).build()


def test_unknown_package_lists_the_entry_points(tmp_path, oscillator_physics):
    path = write(tmp_path, DECLARED.replace('type = "test-oscillator"', 'type = "oscilator"'))
    with pytest.raises(sph.SceneError, match=r"packages\[0\]: unknown type 'oscilator' "
                                             r"\(entry points in 'spheral.physics'\); allowed: "
                                             r"\[.*'test-oscillator'"):
        scenes.load(path).build()


def test_unknown_package_argument(tmp_path, oscillator_physics):
    path = write(tmp_path, DECLARED.replace("cfl = 0.05", "cfll = 0.05"))
    with pytest.raises(sph.SceneError, match=r"line \d+: packages\[0\]: unknown key 'cfll' for "
                                             r"Oscillator; allowed keys: \['omega', 'cfl'\]"):
        scenes.load(path).build()


def test_unknown_integrator_argument(tmp_path, oscillator_physics):
    path = write(tmp_path, DECLARED.replace("dt_max = 0.05", "dt_maximum = 0.05"))
    with pytest.raises(sph.SceneError, match=r"line 8: integrator: unknown key 'dt_maximum' for "
                                             r"SynchronousRK2; allowed keys: \[.*'dt_max'"):
        scenes.load(path).build()


def test_bad_integrator_value_is_named(tmp_path, oscillator_physics):
    path = write(tmp_path, DECLARED.replace("dt_max = 0.05", "dt_max = -1.0"))
    with pytest.raises(sph.SceneError, match=r"integrator: SynchronousRK2: .*dt_max"):
        scenes.load(path).build()


def test_unknown_integrator(tmp_path, oscillator_physics):
    path = write(tmp_path, DECLARED)
    with pytest.raises(sph.SceneError, match=r"integrator: unknown type 'Euler' \(entry points "
                                             r"in 'spheral.integrators'\); allowed: \[.*"
                                             r"'ForwardEuler'"):
        scenes.load(path, integrator="Euler").build()


def test_declared_form_rejects_named_form_keys(tmp_path):
    path = write(tmp_path, "dimension = 1\n[options]\nn = 3\n")
    with pytest.raises(sph.SceneError, match=r"line 2: top level: unknown key 'options' for a "
                                             r"file without 'scene'"):
        load_file(path)


def test_error_line_is_that_of_the_entry_at_fault(tmp_path, oscillator_physics):
    text = DECLARED + """
    [[node_lists]]
    name = "more"
    type = "Solid"
    lattice = { n = 2, xmin = [0.0], xmax = [1.0] }
    """
    path = write(tmp_path, text)
    lines = textwrap.dedent(text).splitlines()
    expected = 1 + max(i for i, line in enumerate(lines) if line.startswith('type = "Solid"'))
    with pytest.raises(sph.SceneError, match=rf"line {expected}: node_lists\[1\]: unknown type "
                                             r"'Solid'"):
        scenes.load(path).build()


def test_declared_sph_problem_from_the_examples():
    path = Path(__file__).resolve().parents[2] / "examples" / "sod_declared.toml"
    p = scenes.load(str(path)).build()
    integ = p.integrator
    assert [q.label() for q in integ.packages] == ["MonaghanGingoldViscosity", "SPH",
                                                   "SmoothingScale(ideal)"]
    assert [type(b).__name__ for b in integ.boundaries] == ["ReflectingBoundary"] * 2
    gas = p.db.node_lists[0]
    assert gas.n_internal == 200 and gas.eos.gamma == 1.4
    np.testing.assert_allclose(gas.H.values[:, 0, 0], 1.0 / (4.01 * 0.005))
    left = gas.position.values[:, 0] < 0.5
    np.testing.assert_allclose(gas.specific_thermal_energy.values,
                               np.where(left, 1.0 / (0.4 * 1.0), 0.1 / (0.4 * 0.125)))
    np.testing.assert_allclose(gas.mass.values, np.where(left, 1.0, 0.125) * 0.005)
    c = Controller(integ, progress=False, print_stats=False)
    c.step(3)
    assert c.cycle == 3
    prof = p.profiles(p.db, c.time)
    assert set(prof) == {"x", "mass density", "specific thermal energy", "velocity"}
    assert prof["mass density"][1] is None


class _Exploding(Oscillator):
    """A plugin package whose constructor raises something other than a SpheralError."""

    def __init__(self, db, omega=1.0, cfl=0.1):
        raise RuntimeError("no license for this solver")


def test_a_package_whose_constructor_raises_is_named(tmp_path):
    plugins.register("spheral.physics", "test-oscillator", _Exploding, override=True)
    try:
        path = write(tmp_path, DECLARED)
        with pytest.raises(sph.SceneError, match=r"packages\[0\]: _Exploding \(entry point "
                           r"'test-oscillator' in group 'spheral.physics'.*\) raised "
                           r"RuntimeError while being created: no license"):
            scenes.load(path).build()
    finally:
        plugins.unregister("spheral.physics", "test-oscillator")
