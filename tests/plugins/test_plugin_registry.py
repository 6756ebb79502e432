"""Entry-point registry: discovery, lazy loading, broken plugins, clashes, autoload switch.

The distributions here are written as ``*.dist-info`` directories into a temporary
``sys.path`` entry (see conftest), so ``importlib.metadata`` reads them like installed ones.
"""

import importlib.metadata
import sys

import pytest

import spheral.plugins as plugins
from spheral import PluginError
from spheral._plugin_registry import PluginRegistry

SCENES = "spheral.scenes"


def scene_module(site, stem="scenes"):
    """A module with two scene factories and a module-level import counter."""
    name = site.module_name(stem)
    site.add_module(name, """
        IMPORTS = []
        IMPORTS.append(1)

        def tube():
            return {"scene": "tube"}

        def blast():
            return {"scene": "blast"}

        NOT_A_SCENE = 42
    """)
    return name


def test_names_reads_metadata_without_importing(fake_site):
    mod = fake_site.module_name("exploding")
    fake_site.add_module(mod, "raise RuntimeError('imported while listing')\n")
    fake_site.add_distribution("exploding-dist", "1.0", {SCENES: {"boom": f"{mod}:make"}})
    assert "boom" in plugins.names(SCENES)
    rows = [r for r in plugins.describe(SCENES) if r.name == "boom"]
    assert rows == [plugins.PluginInfo(SCENES, "boom", "exploding-dist", "1.0", f"{mod}:make")]
    assert mod not in sys.modules


def test_load_is_lazy_and_cached(fake_site):
    mod = scene_module(fake_site)
    fake_site.add_distribution("good-scenes", "2.3", {SCENES: {"tube": f"{mod}:tube"}})
    assert mod not in sys.modules
    first = plugins.load(SCENES, "tube")
    assert first() == {"scene": "tube"}
    assert plugins.load(SCENES, "tube") is first
    assert sys.modules[mod].IMPORTS == [1]


def test_import_error_names_entry_point_value_and_distribution(fake_site):
    good = scene_module(fake_site)
    missing = fake_site.module_name("not_installed")
    broken = fake_site.module_name("broken")
    fake_site.add_module(broken, f"import {missing}\n")
    fake_site.add_distribution("broken-dist", "0.4.1", {SCENES: {"broken": f"{broken}:make"}})
    fake_site.add_distribution("good-dist", "1.0", {SCENES: {"tube": f"{good}:tube"}})

    with pytest.raises(PluginError) as info:
        plugins.load(SCENES, "broken")
    msg = str(info.value)
    assert "'broken'" in msg and f"'{broken}:make'" in msg
    assert "'broken-dist' 0.4.1" in msg
    assert "ModuleNotFoundError" in msg and missing in msg
    assert isinstance(info.value.__cause__, ModuleNotFoundError)
    assert (info.value.group, info.value.name, info.value.distribution) == (
        SCENES, "broken", "broken-dist")
    # the broken plugin breaks neither listing nor loading of the others
    assert {"broken", "tube"} <= set(plugins.names(SCENES))
    assert plugins.load(SCENES, "tube")() == {"scene": "tube"}
    # and it is not cached as a success: it fails again, the same way
    with pytest.raises(PluginError, match="failed to import"):
        plugins.load(SCENES, "broken")


def test_missing_attribute_is_reported_like_an_import_error(fake_site):
    mod = scene_module(fake_site)
    fake_site.add_distribution("typo-dist", "1.0", {SCENES: {"typo": f"{mod}:tubbe"}})
    with pytest.raises(PluginError, match=r"'typo-dist' 1\.0.*failed to import: AttributeError"):
        plugins.load(SCENES, "typo")


def test_wrong_kind_is_reported(fake_site):
    mod = scene_module(fake_site)
    fake_site.add_distribution("odd-dist", "3.1", {SCENES: {"odd": f"{mod}:NOT_A_SCENE"}})
    with pytest.raises(PluginError) as info:
        plugins.load(SCENES, "odd")
    msg = str(info.value)
    assert "wrong kind" in msg and "int instance 42" in msg
    assert f"'{mod}:NOT_A_SCENE'" in msg and "'odd-dist' 3.1" in msg


@pytest.mark.parametrize("group, expected", [
    ("spheral.physics", "spheral.Physics"),
    ("spheral.policies", "spheral.UpdatePolicyBase"),
    ("spheral.integrators", "spheral.Integrator"),
])
def test_wrong_kind_names_the_expected_base_class(fake_site, group, expected):
    mod = scene_module(fake_site)
    fake_site.add_distribution("kind-dist", "1.0", {group: {"wrong": f"{mod}:tube"}})
    with pytest.raises(PluginError) as info:
        plugins.load(group, "wrong")
    msg = str(info.value)
    assert f"callable {mod}:tube" in msg and f"expected a subclass of {expected}" in msg
    assert "'kind-dist' 1.0" in msg


def test_clash_between_distributions_is_reported_not_resolved(fake_site):
    a = scene_module(fake_site, "a")
    b = scene_module(fake_site, "b")
    fake_site.add_distribution("alpha-scenes", "1.0",
                               {SCENES: {"tube": f"{a}:tube", "only-a": f"{a}:blast"}})
    fake_site.add_distribution("beta-scenes", "2.0", {SCENES: {"tube": f"{b}:tube"}})

    assert plugins.names(SCENES).count("tube") == 1
    with pytest.raises(PluginError) as info:
        plugins.load(SCENES, "tube")
    msg = str(info.value)
    assert "offered by 2 entry points" in msg
    assert "'alpha-scenes' 1.0" in msg and "'beta-scenes' 2.0" in msg
    assert f"'{a}:tube'" in msg and f"'{b}:tube'" in msg
    assert a not in sys.modules and b not in sys.modules  # nothing was imported to decide
    assert plugins.load(SCENES, "only-a")() == {"scene": "blast"}

    clash = plugins.clashes(SCENES)[(SCENES, "tube")]
    assert sorted(r.distribution for r in clash) == ["alpha-scenes", "beta-scenes"]
    assert len([r for r in plugins.describe(SCENES) if r.name == "tube"]) == 2


def test_runtime_register_resolves_a_clash_deliberately(fake_site):
    a = scene_module(fake_site, "a")
    b = scene_module(fake_site, "b")
    fake_site.add_distribution("alpha-scenes", "1.0", {SCENES: {"tube": f"{a}:tube"}})
    fake_site.add_distribution("beta-scenes", "2.0", {SCENES: {"tube": f"{b}:tube"}})

    def my_tube():
        return "mine"

    plugins.register(SCENES, "tube", my_tube)
    try:
        assert plugins.load(SCENES, "tube") is my_tube
        assert plugins.names(SCENES).count("tube") == 1
    finally:
        plugins.unregister(SCENES, "tube")
    with pytest.raises(PluginError, match="offered by 2 entry points"):
        plugins.load(SCENES, "tube")


def test_autoload_switch_keeps_builtins_and_runtime_registrations(fake_site, monkeypatch):
    # a stand-in for spheral's own metadata (distribution "pyspheral"): found first on
    # sys.path, so it is the host
    core = scene_module(fake_site, "core")
    third = scene_module(fake_site, "third")
    fake_site.add_distribution("pyspheral", "9.9", {SCENES: {"builtin-tube": f"{core}:tube"}})
    fake_site.add_distribution("third-party", "1.0", {SCENES: {"extra": f"{third}:blast"}})
    assert {"builtin-tube", "extra"} <= set(plugins.names(SCENES))

    monkeypatch.setenv(plugins.AUTOLOAD_ENV, "1")
    assert not plugins.autoload_enabled()
    plugins.register(SCENES, "scripted", lambda: "scripted")
    try:
        assert plugins.names(SCENES) == ("builtin-tube", "scripted")
        assert [r.distribution for r in plugins.describe(SCENES)] == ["pyspheral", "(runtime)"]
        assert plugins.load(SCENES, "builtin-tube")() == {"scene": "tube"}
        with pytest.raises(PluginError) as info:
            plugins.load(SCENES, "extra")
        msg = str(info.value)
        assert "'third-party'" in msg and plugins.AUTOLOAD_ENV in msg
        assert third not in sys.modules
    finally:
        plugins.unregister(SCENES, "scripted")

    monkeypatch.setenv(plugins.AUTOLOAD_ENV, "0")  # "0" means: not disabled
    assert plugins.load(SCENES, "extra")() == {"scene": "blast"}


def test_register_rules(fake_site):
    def first():
        return 1

    def second():
        return 2

    assert plugins.register(SCENES, "reg-test", first) is first
    try:
        with pytest.raises(PluginError, match=r"already registered.*override=True"):
            plugins.register(SCENES, "reg-test", second)
        with pytest.raises(PluginError, match="already registered"):
            plugins.register(SCENES, "reg-test", first)
        plugins.register(SCENES, "reg-test", second, override=True)
        assert plugins.load(SCENES, "reg-test") is second
        row = [r for r in plugins.describe(SCENES) if r.name == "reg-test"]
        assert row == [plugins.PluginInfo(SCENES, "reg-test", "(runtime)", "",
                                          f"{__name__}:test_register_rules.<locals>.second")]
    finally:
        plugins.unregister(SCENES, "reg-test")
    assert "reg-test" not in plugins.names(SCENES)

    with pytest.raises(PluginError, match="cannot register 'bad' in group 'spheral.scenes'"):
        plugins.register(SCENES, "bad", 3.0)
    with pytest.raises(PluginError, match="non-empty string"):
        plugins.register(SCENES, " padded", first)
    with pytest.raises(PluginError, match="was not registered at run time"):
        plugins.unregister(SCENES, "never")


def test_register_as_decorator(fake_site):
    @plugins.register(SCENES, "decorated")
    def build():
        return "built"

    try:
        assert plugins.load(SCENES, "decorated") is build
    finally:
        plugins.unregister(SCENES, "decorated")


def test_unknown_group_and_unknown_name(fake_site):
    with pytest.raises(PluginError, match=r"unknown plugin group 'spheral\.physic'.*spheral\.physics"):
        plugins.names("spheral.physic")
    mod = scene_module(fake_site)
    fake_site.add_distribution("good-dist", "1.0", {SCENES: {"tube": f"{mod}:tube"}})
    with pytest.raises(PluginError, match=r"no plugin named 'tub' in group 'spheral\.scenes'.*tube"):
        plugins.load(SCENES, "tub")


def test_refresh_sees_new_installs(fake_site):
    mod = scene_module(fake_site)
    fake_site.add_distribution("first-dist", "1.0", {SCENES: {"tube": f"{mod}:tube"}})
    before = plugins.names(SCENES)
    assert "blast" not in before
    fake_site.add_distribution("second-dist", "1.0", {SCENES: {"blast": f"{mod}:blast"}})
    assert "blast" in plugins.names(SCENES)  # add_distribution calls refresh()


def test_same_distribution_seen_twice_is_not_a_clash():
    # importlib.metadata already merges one distribution found on two sys.path entries;
    # a custom entry-point source may not, so the registry merges them as well.
    ep = importlib.metadata.EntryPoint("x", "json:dumps", SCENES)
    registry = PluginRegistry(entry_points=lambda group: [ep, ep] if group == SCENES else [])
    assert registry.names(SCENES) == ("x",)
    import json
    assert registry.load(SCENES, "x") is json.dumps
    assert registry.describe(SCENES)[0].distribution == "(unknown distribution)"


def test_validators_are_pluggable_per_group():
    registry = PluginRegistry(validators={"spheral.scenes": lambda obj: None
                                          if isinstance(obj, str) else "not a string"})
    registry.register(SCENES, "s", "a scene file")
    with pytest.raises(PluginError, match="not a string"):
        registry.register(SCENES, "t", 1)
    with pytest.raises(PluginError, match="unknown plugin group 'spheral.physics'"):
        registry.names("spheral.physics")


def test_a_plugin_cannot_shadow_a_built_in(fake_site):
    """A package that registers 'sod' used to disable the built-in ('offered by 2 entry
    points'). The host's own entry point wins, with a warning naming the other
    distribution, whose object stays reachable as 'distribution:name'."""
    from spheral.integrators import SpheralWarning
    from spheral.scenes.sod import Sod

    b = scene_module(fake_site, "b")
    fake_site.add_distribution("shadow-scenes", "1.0", {SCENES: {"sod": f"{b}:tube"}})
    with pytest.warns(SpheralWarning, match=r"'sod' in group 'spheral.scenes' is also offered "
                      r"by .*'shadow-scenes'.*reachable as 'shadow-scenes:sod'"):
        assert plugins.load(SCENES, "sod") is Sod
    assert plugins.load(SCENES, "shadow-scenes:sod")() == {"scene": "tube"}
    assert plugins.load(SCENES, "Shadow_Scenes:sod")() == {"scene": "tube"}
    with pytest.raises(PluginError, match="no plugin named 'nobody:sod'"):
        plugins.load(SCENES, "nobody:sod")
    # and by that name where scenes are looked up (spheral run shadow-scenes:sod)
    from spheral import scenes
    from spheral.errors import SceneError

    assert scenes.get("shadow-scenes:sod")() == {"scene": "tube"}
    with pytest.raises(SceneError, match="nobody:sod"):
        scenes.get("nobody:sod")


def test_the_host_is_the_distribution_that_provides_the_package(fake_site):
    """Recognised from each distribution's own metadata (the top-level packages it
    installs), not by a hard-coded name: the distribution is to be renamed while the import
    name stays (it was renamed once, from spheral to pyspheral)."""
    import importlib.metadata

    from spheral import _plugin_registry as reg

    host = importlib.metadata.distribution("pyspheral")
    assert reg.provides_spheral(host)
    fake_site.add_distribution("spheral-renamed", "9.0", {})
    fake_site.add_distribution("spheral-gravity-like", "1.0", {})
    renamed = fake_site.root / "spheral_renamed-9.0.dist-info"
    (renamed / "top_level.txt").write_text("spheral\n")
    (fake_site.root / "spheral_gravity_like-1.0.dist-info" / "top_level.txt").write_text(
        "spheral_gravity_like\n")
    plugins.refresh()
    assert reg.provides_spheral(importlib.metadata.distribution("spheral-renamed"))
    assert not reg.provides_spheral(importlib.metadata.distribution("spheral-gravity-like"))


def test_system_exit_at_plugin_import_is_contained(fake_site):
    """A plugin module that raised SystemExit at import killed `spheral` with rc 2 and no
    output; it is now that plugin's load failure, naming distribution and entry point."""
    mod = fake_site.add_module(fake_site.module_name("exits"), "raise SystemExit(2)\n")
    fake_site.add_distribution("exit-scenes", "0.1", {SCENES: {"quits": f"{mod}:tube"}})
    with pytest.raises(PluginError, match=r"'quits'.*'exit-scenes'.*failed to import: "
                       r"SystemExit: 2"):
        plugins.load(SCENES, "quits")
    assert plugins.load(SCENES, "sod") is not None     # the others are unaffected


def test_a_plugin_whose_constructor_raises_is_named(fake_site):
    """A plugin scene or integrator whose __init__ raised was reported without its name;
    the error now names the entry point, the distribution and the exception."""
    from spheral import SceneError, scenes

    mod = fake_site.add_module(fake_site.module_name("breaks"), """
from spheral.scenes import Scene
from spheral.integrators import ForwardEuler


class Broken(Scene):
    def __init__(self, **options):
        raise RuntimeError("no such lattice")


class BrokenIntegrator(ForwardEuler):
    def __init__(self, db, packages=(), **kw):
        raise KeyError("solver")
""")
    fake_site.add_distribution("broken-plugins", "0.3", {
        SCENES: {"broken": f"{mod}:Broken"},
        "spheral.integrators": {"BrokenIntegrator": f"{mod}:BrokenIntegrator"}})
    with pytest.raises(SceneError, match=r"scene 'broken' \(entry point 'broken' in group "
                       r"'spheral.scenes' \(distribution 'broken-plugins' 0.3\)\) raised "
                       r"RuntimeError while being created: no such lattice"):
        scenes.load("broken")
    from spheral.scenes._hydro_common import make_integrator

    db = __import__("spheral").DataBase([])
    with pytest.raises(SceneError, match=r"integrator 'BrokenIntegrator' \(entry point "
                       r"'BrokenIntegrator'.*'broken-plugins' 0.3\)\) raised KeyError"):
        make_integrator("BrokenIntegrator", db, [])


def test_a_leftover_record_of_the_old_distribution_name_does_not_hide_the_builtins(fake_site):
    """pip keeps the record of a distribution installed under the old name ``spheral``
    beside ``pyspheral``: both provide the package and list the same entry points. That is
    one object, not a clash."""
    from spheral.scenes.sod import Sod

    fake_site.add_distribution("spheral", "0.1.0", {SCENES: {"sod": "spheral.scenes.sod:Sod"}})
    (fake_site.root / "spheral-0.1.0.dist-info" / "top_level.txt").write_text("spheral\n")
    plugins.refresh()
    assert plugins.load(SCENES, "sod") is Sod
