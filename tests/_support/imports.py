"""Test helper: make the import of one package fail, as where it is not installed."""

import builtins


def block_import(monkeypatch, package):
    """Every ``import package`` (and of its submodules) raises ImportError until the test
    ends."""
    real_import = builtins.__import__

    def blocked(name, *args, **kwargs):
        if name == package or name.startswith(package + "."):
            raise ImportError(f"No module named {package!r}")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", blocked)
