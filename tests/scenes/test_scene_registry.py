"""Scenes: options, lookup by entry-point name, and the scene contract of the plugin group."""

import pytest

import spheral as sph
import spheral.plugins as plugins
from spheral import scenes
from spheral.scenes import Option, Problem, Scene


class Tiny(Scene):
    name = "tiny"
    description = "a scene for option tests"
    options = (
        Option("n", 10, int, "resolution"),
        Option("flag", False, bool, "a switch"),
        Option("kernel", "WendlandC4", str, "kernel", ("WendlandC4", "CubicSpline")),
    )

    def build(self):
        return Problem(db=None, integrator=None, goal_time=1.0, info=dict(self.params))


@pytest.mark.parametrize("text, value", [("true", True), ("No", False), ("1", True),
                                         ("off", False), (True, True), (0, False)])
def test_bool_options(text, value):
    assert Tiny(flag=text).params["flag"] is value


@pytest.mark.parametrize("bad", ["maybe", 2, "", 0.5])
def test_bad_bool_options(bad):
    with pytest.raises(sph.SceneError, match="option 'flag' expects bool"):
        Tiny(flag=bad)


@pytest.mark.parametrize("text, value", [("12", 12), ("1e3", 1000), (7.0, 7)])
def test_int_options(text, value):
    assert Tiny(n=text).params["n"] == value


@pytest.mark.parametrize("bad", ["12.5", "many", 2.5])
def test_bad_int_options(bad):
    with pytest.raises(sph.SceneError, match="option 'n' expects int"):
        Tiny(n=bad)


def test_choices_and_unknown_options():
    with pytest.raises(sph.SceneError, match=r"option 'kernel' must be one of \['WendlandC4', "
                                             r"'CubicSpline'\], got 'Gauss'"):
        Tiny(kernel="Gauss")
    with pytest.raises(sph.SceneError, match=r"unknown option\(s\) \['m'\]; allowed: "):
        Tiny(m=3)
    assert Tiny().params == {"n": 10, "flag": False, "kernel": "WendlandC4"}


def test_option_lookup_and_spec():
    assert Tiny.option("n").default == 10
    assert Tiny.option_names() == ("n", "flag", "kernel")
    with pytest.raises(sph.SceneError, match=r"scene 'tiny' has no option 'm'; its options are"):
        Tiny.option("m")
    assert Tiny(n=3).spec() == {"kind": "entry_point", "name": "tiny",
                                "options": {"n": 3, "flag": False, "kernel": "WendlandC4"}}


@pytest.fixture
def tiny_registered():
    plugins.register("spheral.scenes", "tiny", Tiny, override=True)
    yield
    plugins.unregister("spheral.scenes", "tiny")


def test_load_by_name(tiny_registered):
    assert "tiny" in scenes.names()
    s = scenes.load("tiny", n="5")
    assert isinstance(s, Tiny) and s.params["n"] == 5
    assert s.build().info["n"] == 5


def test_unknown_scene_lists_available(tiny_registered):
    with pytest.raises(sph.SceneError, match=r"unknown scene 'tinny'; available scenes: \[.*"
                                             r"'tiny'"):
        scenes.load("tinny")


def test_factories_and_instances():
    def factory(**options):
        return Tiny(**options)
    plugins.register("spheral.scenes", "tiny-factory", factory)
    plugins.register("spheral.scenes", "tiny-instance", Tiny(n=4))
    try:
        assert scenes.load("tiny-factory", n=2).params["n"] == 2
        assert scenes.load("tiny-instance").params["n"] == 4
        assert scenes.load("tiny-instance", n=6).params["n"] == 6
    finally:
        plugins.unregister("spheral.scenes", "tiny-factory")
        plugins.unregister("spheral.scenes", "tiny-instance")


def test_a_factory_must_return_a_scene():
    plugins.register("spheral.scenes", "not-a-scene", lambda **kw: 42)
    try:
        with pytest.raises(sph.SceneError, match="its factory returned a int"):
            scenes.load("not-a-scene")
    finally:
        plugins.unregister("spheral.scenes", "not-a-scene")


def test_the_plugin_group_checks_scene_classes():
    class NotAScene:
        pass
    with pytest.raises(sph.PluginError, match="expected a subclass of spheral.scenes.Scene"):
        plugins.register("spheral.scenes", "bad", NotAScene)


def test_scene_files_are_recognised(tmp_path):
    assert scenes.is_scene_file("x.toml")
    assert not scenes.is_scene_file("sod")
    f = tmp_path / "setup"
    f.write_text('scene = "tiny"\n')
    assert scenes.is_scene_file(str(f))


def test_built_in_scenes_are_registered_as_entry_points():
    rows = {r.name: r for r in plugins.describe("spheral.scenes")}
    for name in ("sod", "noh", "sedov", "acoustic"):
        assert name in rows, f"scene {name!r} is not an entry point of spheral.scenes"
        assert rows[name].distribution == "pyspheral"
