"""The documentation builds with warnings as errors, its gallery runs every example, and its
API reference lists every public name.

``python -m sphinx -W -b html docs OUT`` is what a release runs; here the build goes to a
temporary directory. The gallery executes each ``examples/*.py`` script (a failing example
fails the build), so this is also the test that the examples run at their default
resolutions and write their plots."""

import re
import subprocess
import sys
from pathlib import Path

import pytest

import spheral

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    out = tmp_path_factory.mktemp("docs-html")
    proc = subprocess.run(
        [sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", "-b", "html",
         str(DOCS), str(out)],
        cwd=ROOT, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, f"sphinx failed:\n{proc.stdout[-4000:]}\n{proc.stderr[-8000:]}"
    return out


@pytest.mark.timeout(1000)
def test_docs_build_without_warnings(built):
    assert (built / "index.html").is_file()
    for page in ("install", "first_script", "state_model", "integrators", "boundaries",
                 "scenes", "output", "restarts", "parallel", "plugins", "benchmarks",
                 "errors"):
        assert (built / "guide" / f"{page}.html").is_file(), page
    for page in ("cli", "vocabulary"):
        assert (built / f"{page}.html").is_file(), page


@pytest.mark.timeout(1000)
def test_gallery_runs_every_example_and_shows_its_plots(built):
    examples = sorted(p.stem for p in (ROOT / "examples").glob("*.py"))
    assert examples
    for stem in examples:
        page = (built / "auto_examples" / f"{stem}.html").read_text()
        src = (ROOT / "examples" / f"{stem}.py").read_text()
        # an example that writes a plot shows it (moved from the script's working directory)
        if re.search(r"\.png", src):
            assert f"sphx_glr_{stem}_001.png" in page, stem
            assert (built / "_images" / f"sphx_glr_{stem}_001.png").is_file(), stem
        # and what it printed, without a warning
        assert "sphx-glr-script-out" in page, stem
        assert "Warning" not in page.split("sphx-glr-script-out", 1)[1].split("</pre>", 1)[0], stem
    assert not list((ROOT / "examples").glob("*.png")), "a plot was left in examples/"


@pytest.mark.timeout(1000)
def test_api_reference_lists_every_public_name(built):
    text = (built / "api" / "spheral.html").read_text()
    for name in spheral.__all__:
        if name.startswith("__") or isinstance(getattr(spheral, name), type(spheral)):
            continue
        assert f"spheral.{name}" in text, name
