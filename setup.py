"""Build the Cython kernels in ``spheral/_kernels``.

Every ``spheral/_kernels/*.pyx`` becomes an extension ``spheral._kernels.<name>``; adding a
kernel needs no edit here. Compiler directives are set once, here, for all kernels.
"""
import platform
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


def _flags(stem):
    if stem.endswith("_avx2"):
        return ["-O3", "-mavx2", "-mno-fma"]
    return ["-O3"]


extensions = [
    Extension(
        f"spheral._kernels.{pyx.stem}",
        [str(pyx)],
        extra_compile_args=_flags(pyx.stem),
        define_macros=[("NPY_NO_DEPRECATED_API", "NPY_1_7_API_VERSION")],
    )
    for pyx in sorted(Path("spheral/_kernels").glob("*.pyx"))
    if X86_64 or not pyx.stem.endswith("_avx2")
]

setup(ext_modules=cythonize(extensions, compiler_directives=DIRECTIVES, quiet=True))
