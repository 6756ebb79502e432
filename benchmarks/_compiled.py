"""Benchmark-only Cython modules, built on first use and cached.

The package ships only what it runs. A reference loop that exists to be timed (such as
``_plain_pairs.pyx``, the plain C pair loop of ``bench_sph.py``) lives here and is compiled
the first time a benchmark asks for it, with the package's compiler directives (in the
source's header) and ``-O3``, against the installed ``spheral`` (for its ``.pxd`` files).
The build goes to ``benchmarks/.build/<key>``, the key a hash of the source, the Python
ABI and the spheral and Cython versions, so an edit or an upgrade builds again and
anything else reuses it.
"""

import hashlib
import importlib.util
import os
import sys
import sysconfig
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
BUILD = HERE / ".build"


def _key(source):
    import Cython
    import spheral

    h = hashlib.sha256(source.read_bytes())
    for part in (sysconfig.get_config_var("EXT_SUFFIX") or "", spheral.__version__,
                 Cython.__version__, os.path.dirname(spheral.__file__)):
        h.update(part.encode())
    return h.hexdigest()[:16]


def _build(name, source, out):
    import numpy as np
    from Cython.Build import cythonize
    from setuptools import Distribution, Extension

    ext = Extension(name, [str(source)], extra_compile_args=["-O3"],
                    include_dirs=[np.get_include()],
                    define_macros=[("NPY_NO_DEPRECATED_API", "NPY_1_7_API_VERSION")])
    # build in a temporary directory beside the cache, then move the module in: a run
    # killed half-way leaves no partial module under the key
    out.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=out.parent) as tmp:
        modules = cythonize([ext], build_dir=tmp, quiet=True)
        dist = Distribution({"ext_modules": modules, "script_name": "benchmarks"})
        cmd = dist.get_command_obj("build_ext")
        cmd.build_lib = os.path.join(tmp, "lib")
        cmd.build_temp = os.path.join(tmp, "temp")
        cmd.ensure_finalized()
        cmd.run()
        built = [Path(p) for p in cmd.get_outputs()]
        out.mkdir(exist_ok=True)
        for p in built:
            os.replace(p, out / p.name)


def load(name):
    """The module built from ``benchmarks/<name>.pyx``, compiled on the first call.

    Raises
    ------
    RuntimeError
        Cython or setuptools is not installed (both come with the test extras).
    """
    try:
        import Cython  # noqa: F401
        import setuptools  # noqa: F401
    except ImportError as exc:
        raise RuntimeError(f"the benchmark module {name} is built on first use and needs "
                           f"Cython and setuptools ({exc}); pip install -e '.[test]' "
                           "installs both") from None
    source = HERE / f"{name}.pyx"
    out = BUILD / _key(source)
    suffix = sysconfig.get_config_var("EXT_SUFFIX") or ".so"
    path = out / f"{name}{suffix}"
    if not path.exists():
        print(f"building the benchmark module {name} (once) ...", file=sys.stderr, flush=True)
        _build(name, source, out)
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module
