"""The script in the README runs and gives the answer it promises."""

import contextlib
import io
import re
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[1] / "README.md"


def test_readme_script_runs_and_gives_the_shocked_density():
    text = README.read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    assert blocks, "README has no python example"
    out = io.StringIO()
    namespace = {}
    with contextlib.redirect_stdout(out):
        exec(compile(blocks[0], str(README), "exec"), namespace)
    rho = namespace["nodes"].mass_density[10:30].mean()
    assert rho == pytest.approx(4.0, rel=0.05)


def test_readme_pictures_and_paths_exist():
    text = README.read_text()
    root = README.parent
    pictures = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", text)
    assert pictures
    for path in pictures:
        assert (root / path).is_file(), path
    # links into the docs and the tree
    for path in re.findall(r"\]\(((?!https?:)[^)#]+)\)", text):
        assert (root / path).exists(), path
    for path in re.findall(r"`((?:benchmarks|tests|spheral|examples|docs)/[\w./-]+)`", text):
        if "<" not in path and "*" not in path and "_build" not in path:
            assert (root / path).exists(), path


def test_ci_runs_the_readme_test_command_verbatim():
    commands = re.findall(r"```bash\n(.*?)```", README.read_text(), flags=re.S)[0].splitlines()
    ci = (README.parent / ".ci" / "run").read_text().splitlines()
    assert commands[1] in ci


def test_citation_names_this_version():
    import spheral

    text = (README.parent / "CITATION.cff").read_text()
    assert f"version: {spheral.__version__}\n" in text
    assert "Spheral" in text and "Owen" in text
