"""Test-session hooks for every test path (tests/ and the plugins' tests).

An optional dependency that is not installed skips the cases parametrised over the
integrators that need it, instead of failing them: ``spheral.plugins.names`` lists every
registered integrator whether or not it can run here.
"""

import importlib

import pytest

# integrator name -> the module it needs (an extra of the package)
_NEEDS = {"CVODEIntegrator": ("sksundae", "scikit-sundae, pip install 'pyspheral[implicit]'")}


def _importable(module):
    try:
        importlib.import_module(module)
    except ImportError:
        return False
    return True


def _missing():
    return {name: why for name, (module, why) in _NEEDS.items() if not _importable(module)}


def pytest_collection_modifyitems(config, items):
    missing = _missing()
    if not missing:
        return
    for item in items:
        params = getattr(getattr(item, "callspec", None), "params", {})
        for value in params.values():
            name = value if isinstance(value, str) else getattr(value, "__name__", None)
            if name in missing:
                item.add_marker(pytest.mark.skip(reason=f"{name} needs {missing[name]}"))
                break
