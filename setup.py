"""Build the Cython kernels in ``spheral/_kernels``.

Every ``spheral/_kernels/*.pyx`` becomes an extension ``spheral._kernels.<name>``; adding a
kernel needs no edit here. Compiler directives are set once, here, for all kernels.
"""
import contextlib
import os
import platform
import tempfile
from pathlib import Path

from Cython.Build import cythonize
from setuptools import Extension, setup

DIRECTIVES = {
    "language_level": 3,
    "boundscheck": False,
    "wraparound": False,
    "cdivision": True,
    "initializedcheck": False,
    "nonecheck": False,
    "embedsignature": True,
}

# A kernel named ``*_avx2`` is a second build of another kernel's source for processors
# with AVX2 (chosen at run time); it exists on x86-64 only, and FMA stays off there so its
# results are the same bit for bit.
X86_64 = platform.machine().lower() in ("x86_64", "amd64")


# The pair passes, the neighbour search and the per-node passes, which run on several
# threads (Cython prange), are built with OpenMP where the compiler has it; without it (or
# with SPHERAL_NO_OPENMP=1) they build and run on one thread, with the same results.
THREADED = ("_sph_hydro", "_sph_density", "_sph_nodes", "_sph_conduction", "_pair_blocks",
            "_neighbors", "_smoothing")


def _openmp_flag():
    if os.environ.get("SPHERAL_NO_OPENMP", "").strip() not in ("", "0"):
        return None
    from setuptools._distutils.ccompiler import new_compiler
    from setuptools._distutils.sysconfig import customize_compiler

    cc = new_compiler()
    customize_compiler(cc)
    with tempfile.TemporaryDirectory() as tmp:
        src = os.path.join(tmp, "omp.c")
        with open(src, "w") as f:
            f.write("#include <omp.h>\nint main(void) { return omp_get_max_threads() < 1; }\n")
        try:
            with open(os.devnull, "w") as null, contextlib.redirect_stderr(null):
                objs = cc.compile([src], output_dir=tmp, extra_postargs=["-fopenmp"])
                cc.link_executable(objs, os.path.join(tmp, "omp"), extra_postargs=["-fopenmp"])
        except Exception:
            return None
    return "-fopenmp"


OPENMP = _openmp_flag()


def _flags(stem):
    flags = ["-O3"]
    if stem.endswith("_avx2"):
        flags += ["-mavx2", "-mno-fma"]
    if OPENMP and stem.removesuffix("_avx2") in THREADED:
        flags.append(OPENMP)
    return flags


def _link(stem):
    return [OPENMP] if OPENMP and stem.removesuffix("_avx2") in THREADED else []


extensions = [
    Extension(
        f"spheral._kernels.{pyx.stem}",
        [str(pyx)],
        extra_compile_args=_flags(pyx.stem),
        extra_link_args=_link(pyx.stem),
        define_macros=[("NPY_NO_DEPRECATED_API", "NPY_1_7_API_VERSION")],
    )
    for pyx in sorted(Path("spheral/_kernels").glob("*.pyx"))
    if X86_64 or not pyx.stem.endswith("_avx2")
]

setup(ext_modules=cythonize(extensions, compiler_directives=DIRECTIVES, quiet=True))
