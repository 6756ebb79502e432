"""``spheral redivide``: a restart moved to another MPI rank count (see docs/cli.rst)."""

import os
import tempfile

from . import parallel
from ._run_guard import UsageError
from .io import gather_restart, scatter_restart
from .io._ranks import logical_path, names_divided_set
from .io.restart import read_verified

__all__ = ["cmd_redivide"]

EXIT_OK = 0


def cmd_redivide(args):
    """Rewrite ``args.file`` (a divided run's set, or a serial file) for ``args.ranks``
    ranks into ``args.out``; print the files and the command that continues from them."""
    if parallel.size > 1:
        raise UsageError("spheral redivide works on files: run it without mpiexec")
    k, src, out = args.ranks, args.file, args.out
    if k < 1:
        raise UsageError(f"--ranks must be at least 1, got {k}")
    divided = names_divided_set(src)
    if not divided:
        n = int(read_verified(src).attrs.get("n_ranks", 1))
        if n > 1:
            raise UsageError(f"{src!r} is one rank's file of a divided run: give the logical "
                             f"name, {logical_path(src)!r}")
        if k == 1:
            raise UsageError(f"{src!r} is a serial restart file already")
    if out is None:
        if k > 1:
            raise UsageError("--out is needed for K > 1 (the files of FILE's own name may "
                             "be another rank count's)")
        out = src
    if not divided:
        written = scatter_restart(src, k, out)
    elif k == 1:
        written = [gather_restart(src, out)]
    else:
        parent = os.path.dirname(os.path.abspath(out))
        os.makedirs(parent, exist_ok=True)
        with tempfile.TemporaryDirectory(dir=parent) as tmp:
            whole = gather_restart(src, os.path.join(tmp, "gathered.h5"))
            written = scatter_restart(whole, k, out)
    for f in written:
        print(f)
    print(f"continue with: {'mpiexec -n %d ' % k if k > 1 else ''}spheral restart {out}")
    return EXIT_OK
