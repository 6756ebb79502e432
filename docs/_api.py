"""Writes the API reference pages (``api/*.rst``) from the modules' ``__all__`` at each
build, so that the reference lists every public name and nothing else."""

import importlib
import inspect
import re
from pathlib import Path

_SRC = Path(__file__).resolve().parents[1] / "spheral"

#: module -> one line on what it holds; the reference has one page per module
MODULES = {
    "spheral": "The top-level API: fields, node lists, the State model, policies, physics "
               "packages, integrators, the Controller and the errors.",
    "spheral.state": "State, StateDerivatives and the update-policy family.",
    "spheral.integrators": "The time integrators and their statistics.",
    "spheral.physics": "The physics-package base class.",
    "spheral.physics.hydro": "The SPH hydrodynamics package and its policies.",
    "spheral.boundaries": "Boundary conditions and the ghost-node API.",
    "spheral.kernels": "Interpolation kernels.",
    "spheral.eos": "Equations of state.",
    "spheral.neighbors": "Neighbour search and the connectivity map.",
    "spheral.field_names": "The registry's field names.",
    "spheral.analytic": "Exact solutions: Riemann problems, Noh, Sedov, sound waves.",
    "spheral.scenes": "Built-in scenes, scene files and the Scene base class.",
    "spheral.controller": "The Controller: runs, periodic output, restarts, conservation.",
    "spheral.io": "Restart files, snapshots and the XDMF time series.",
    "spheral.plugins": "Entry-point discovery of plugin packages.",
    "spheral.parallel": "MPI through mpi4py (a serial no-op without it).",
    "spheral.threads": "OpenMP threads of the compiled passes.",
    "spheral.plotting": "Profile plots.",
    "spheral.bench": "The work-precision benchmark behind ``spheral bench``.",
    "spheral.errors": "The exception and warning hierarchy.",
}


def _kind(obj):
    if inspect.isclass(obj):
        return "class"
    if callable(obj):
        return "function"
    if inspect.ismodule(obj):
        return "module"
    return "data"


def _data_doc(name):
    """The ``#:`` comment above the assignment of the module constant ``name`` in the
    sources (the defining module, wherever the name is re-exported), or ""."""
    pat = re.compile(rf"^{re.escape(name)}\s*(:[^=]*)?=")
    for path in sorted(_SRC.rglob("*.py")):
        lines = path.read_text().splitlines()
        for k, line in enumerate(lines):
            if pat.match(line):
                doc = []
                j = k - 1
                while j >= 0 and lines[j].lstrip().startswith("#:"):
                    doc.insert(0, lines[j].lstrip()[2:].strip())
                    j -= 1
                if doc:
                    return " ".join(doc)
    return ""


def _value(obj):
    text = repr(obj)
    return text if len(text) <= 60 else None


def write_api_pages(api_dir):
    api_dir = Path(api_dir)
    api_dir.mkdir(exist_ok=True)
    stubs = set()           # the autosummary stubs of today's names
    index = ["API reference", "=============", "",
             "Every public name, module by module: what each module's ``__all__`` holds.",
             "", ".. toctree::", "   :maxdepth: 1", ""]
    import spheral

    top = {id(getattr(spheral, a)): a for a in spheral.__all__
           if _kind(getattr(spheral, a)) in ("class", "function")}
    for name, blurb in MODULES.items():
        mod = importlib.import_module(name)
        public = list(dict.fromkeys(getattr(mod, "__all__", ())))
        groups = {"class": [], "function": [], "data": []}
        elsewhere = []          # documented on the top-level page
        for attr in public:
            obj = getattr(mod, attr)
            kind = _kind(obj)
            if kind == "module":
                continue        # submodules have pages of their own
            if name != "spheral" and kind != "data" and top.get(id(obj)) == attr:
                elsewhere.append((kind, attr))
                continue
            groups[kind].append(attr)
        lines = [f"``{name}``", "=" * (len(name) + 4), "", f".. automodule:: {name}",
                 "   :no-members:", "", blurb, ""]
        for kind, title in (("class", "Classes"), ("function", "Functions")):
            names = groups[kind]
            if not names:
                continue
            lines += [title, "-" * len(title), "", f".. currentmodule:: {name}", "",
                      ".. autosummary::", "   :toctree: generated/",
                      *(["   :template: class.rst"] if kind == "class" else []), "",
                      *(f"   {n}" for n in names), ""]
            stubs.update(f"{name}.{n}" for n in names)
        if groups["data"]:
            lines += ["Constants", "---------", "", f".. currentmodule:: {name}", ""]
            for attr in groups["data"]:
                value = _value(getattr(mod, attr))
                lines += [f".. py:data:: {attr}"]
                if value is not None:
                    lines += [f"   :value: {value}"]
                lines += ["", f"   {_data_doc(attr) or 'See the module documentation above.'}", ""]
        if elsewhere:
            roles = {"class": "class", "function": "func"}
            lines += ["Also in this module", "-------------------", "",
                      "Documented with the top-level names: "
                      + ", ".join(f":{roles[k]}:`spheral.{a}`" for k, a in elsewhere) + ".", ""]
        page = api_dir / f"{name}.rst"
        text = "\n".join(lines)
        if not page.exists() or page.read_text() != text:
            page.write_text(text)
        index.append(f"   {name}")
    # a stub left from a name that moved or went would be read as a second description
    for stub in (api_dir / "generated").glob("*.rst"):
        if stub.stem not in stubs:
            stub.unlink(missing_ok=True)
    text = "\n".join(index) + "\n"
    page = api_dir / "index.rst"
    if not page.exists() or page.read_text() != text:
        page.write_text(text)
