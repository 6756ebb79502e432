"""The plugin distributions in plugins/, found through their real installed metadata.

The README's test command installs ``plugins/*/`` next to spheral; these tests fail with an
instruction when that was skipped.
"""

import importlib.metadata
import json
import os
import pathlib
import subprocess
import sys

import numpy as np
import pytest

import spheral
import spheral.plugins as plugins

PLUGINS = {
    "spheral-gravity": {("spheral.physics", "ConstantGravity"), ("spheral.physics", "SelfGravity"),
                        ("spheral.scenes", "hydrostatic-atmosphere")},
    "spheral-damping": {("spheral.policies", "DampedIncrementState"),
                        ("spheral.physics", "VelocityDamping")},
}
PLUGIN_MODULES = ("spheral_gravity", "spheral_damping")
CORE = pathlib.Path(spheral.__file__).parent


@pytest.fixture(scope="module", autouse=True)
def installed():
    plugins.refresh()
    missing = []
    for dist in PLUGINS:
        try:
            importlib.metadata.distribution(dist)
        except importlib.metadata.PackageNotFoundError:
            missing.append(dist)
    if missing:
        pytest.fail(f"plugin distributions {missing} are not installed; run the README's test "
                    f"command (pip install -e '.[test]' plugins/*/)")


def test_entry_points_are_discovered_with_distribution_and_version():
    rows = plugins.describe()
    for dist, entries in PLUGINS.items():
        version = importlib.metadata.version(dist)
        mine = {(r.group, r.name) for r in rows if r.distribution == dist}
        assert mine == entries
        assert {r.version for r in rows if r.distribution == dist} == {version}
    for group, name in set().union(*PLUGINS.values()):
        assert name in plugins.names(group)
    assert plugins.clashes() == {}


def test_every_installed_entry_point_loads_and_fits_its_group():
    for row in plugins.describe():
        obj = plugins.load(row.group, row.name)
        assert plugins.validators[row.group](obj) is None, row


def test_plugin_objects_come_from_their_distributions():
    gravity = plugins.load("spheral.physics", "ConstantGravity")
    damped = plugins.load("spheral.policies", "DampedIncrementState")
    assert gravity.__module__.startswith("spheral_gravity")
    assert damped.__module__.startswith("spheral_damping")
    from spheral.physics import Physics
    from spheral.state import IncrementState
    assert issubclass(gravity, Physics) and issubclass(damped, IncrementState)


def test_core_source_never_names_the_plugins():
    offenders = []
    for path in CORE.rglob("*"):
        if path.suffix not in {".py", ".pyx", ".pxd", ".toml", ".txt", ".cfg"}:
            continue
        text = path.read_text(errors="replace")
        offenders += [f"{path.relative_to(CORE)}: {m}" for m in PLUGIN_MODULES if m in text]
    assert offenders == []


def _run(code, **env):
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env={**os.environ, **env}, check=True, timeout=60)
    return json.loads(out.stdout.strip().splitlines()[-1])


LIST_AND_REPORT = """
import json, sys
import spheral, spheral.plugins as p
names = {g: list(p.names(g)) for g in p.GROUPS}
rows = p.describe()
print(json.dumps({"names": names, "dists": sorted({r.distribution for r in rows}),
                  "imported": sorted(m for m in sys.modules
                                     if m.split('.')[0] in ("spheral_gravity", "spheral_damping"))}))
"""


def test_listing_imports_no_plugin():
    report = _run(LIST_AND_REPORT)
    assert "ConstantGravity" in report["names"]["spheral.physics"]
    assert {"spheral-gravity", "spheral-damping"} <= set(report["dists"])
    assert report["imported"] == []


def test_autoload_switch_hides_installed_plugins():
    report = _run(LIST_AND_REPORT, SPHERAL_DISABLE_PLUGIN_AUTOLOAD="1")
    assert report["dists"] == ["pyspheral"]
    assert "ConstantGravity" not in report["names"]["spheral.physics"]
    assert "IncrementState" in report["names"]["spheral.policies"]
    assert "DampedIncrementState" not in report["names"]["spheral.policies"]


@pytest.mark.parametrize("integrator", plugins.names("spheral.integrators"))
def test_plugins_loaded_by_entry_point_run_in_every_integrator(integrator):
    """ConstantGravity + VelocityDamping, both found by entry point, in each integrator.

    dv/dt = g - v/tau has v = g tau + (v0 - g tau) exp(-t/tau), which the damped policy
    reproduces exactly whatever the staging; the contract check runs on construction. An
    ``adaptive`` method (CVODE) integrates the policy's serialized rate instead, to its
    tolerance, which is relative to the scale of the field.
    """
    from spheral import DataBase, NodeList

    Gravity = plugins.load("spheral.physics", "ConstantGravity")
    Damping = plugins.load("spheral.physics", "VelocityDamping")
    Integrator = plugins.load("spheral.integrators", integrator)
    nl = NodeList("dust", n=4, dim=2)
    nl.position.values[...] = [[1.0, 9.0], [2.0, 8.0], [3.0, 7.5], [4.0, 7.0]]
    nl.velocity.values[...] = [[1.0, 3.0], [2.0, 2.5], [1.5, 2.0], [3.0, 1.0]]
    v0 = nl.velocity.values.copy()
    g, tau = (0.25, -1.0), 0.5
    adaptive = getattr(Integrator, "adaptive", False)
    integ = Integrator(DataBase([nl]), [Gravity(g), Damping(tau)], dt_min=0.05, dt_max=0.05,
                       **({"rtol": 1e-10} if adaptive else {}))
    while integ.current_time < 1.0 - 1e-12:
        integ.step(1.0)
    t = integ.current_time
    terminal = np.asarray(g) * tau
    np.testing.assert_allclose(nl.velocity.values,
                               terminal + (v0 - terminal) * np.exp(-t / tau),
                               rtol=1e-7 if adaptive else 1e-12,
                               atol=1e-7 * np.max(np.abs(v0)) if adaptive else 0.0)
