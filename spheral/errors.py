"""Every exception spheral raises.

All of them derive from :class:`SpheralError`, so ``except sph.SpheralError`` catches any
failure of the library while letting programming errors elsewhere propagate. Messages name
the field, key, node list, package or plugin at fault, say what was expected and what came,
and where possible how to fix it.
"""

__all__ = [
    "SpheralError",
    "ValidationError",
    "InitialStateError",
    "FieldError",
    "RegistryKeyError",
    "PolicyError",
    "MissingDerivativeError",
    "AmbiguousDerivativeError",
    "ShapeMismatchError",
    "CircularDependencyError",
    "UnknownDependencyError",
    "NonFiniteError",
    "DomainError",
    "PhysicsError",
    "ContractError",
    "IntegratorError",
    "StepFailedError",
    "TimeStepError",
    "SolverError",
    "NeighborError",
    "BoundaryError",
    "PluginError",
    "RestartError",
    "SceneError",
    "ParallelError",
    "SpheralWarning",
]


class SpheralError(Exception):
    """Base class of every error raised by spheral."""


class ValidationError(SpheralError, ValueError):
    """A parameter or argument has the wrong type, shape or range."""


class InitialStateError(ValidationError):
    """The state a run starts from is not physical (non-finite or out-of-domain values, a
    malformed H, a node outside a boundary): refused before the first step advances it."""


class FieldError(SpheralError, ValueError):
    """A Field or FieldList was built or used inconsistently (shape, node list, size)."""


class RegistryKeyError(SpheralError, KeyError):
    """A key is not registered in a State or StateDerivatives (enrolling a field again under
    its key is allowed and replaces the entry)."""

    def __str__(self):  # KeyError quotes its argument; keep the message readable
        return str(self.args[0]) if self.args else ""


class PolicyError(SpheralError):
    """An update policy cannot be applied as configured."""


class MissingDerivativeError(PolicyError, RegistryKeyError):
    """A policy found no derivative (``delta ...``) or replacement (``new ...``) entry."""


class AmbiguousDerivativeError(PolicyError):
    """A non-wildcard increment policy matched more than one derivative field."""


class ShapeMismatchError(PolicyError, FieldError):
    """State and derivative (or replacement) values have different shapes."""


class CircularDependencyError(PolicyError):
    """The update-policy dependency graph has a cycle."""


class UnknownDependencyError(PolicyError):
    """A policy depends on a field name that is not registered in the State."""


class NonFiniteError(SpheralError, FloatingPointError):
    """An update produced NaN or infinity; names the field, node list and first bad nodes."""


class DomainError(SpheralError, FloatingPointError):
    """An update left the equation of state's domain (negative thermal energy of a gamma-law
    gas, non-positive density) by more than round-off; names the field, node list and first
    bad nodes. Integrators treat it as a failed try, like :class:`NonFiniteError`."""


class PhysicsError(SpheralError):
    """A physics package is misconfigured or failed inside one of its hooks."""


class ContractError(PhysicsError):
    """A package's registered state, derivatives and policies do not fit together."""


class IntegratorError(SpheralError):
    """An integrator is misconfigured."""


class StepFailedError(IntegratorError):
    """A time step could not be completed; the state is left as it was before the step."""


class TimeStepError(IntegratorError):
    """No valid time step could be chosen (all votes non-positive, or dt below dt_min)."""


class SolverError(IntegratorError):
    """A root or fixed-point iteration of an exact solution (the Riemann solver, the Sedov
    similarity solution) did not converge. An implicit integrator's failed solve is a
    rejected try, retried with a smaller dt; after the last try it is a
    :class:`StepFailedError`."""


class NeighborError(SpheralError):
    """Neighbour search or connectivity was requested with invalid input."""


class BoundaryError(SpheralError):
    """A boundary condition is misconfigured or was applied to an unsupported field."""


class PluginError(SpheralError):
    """A plugin entry point failed to load or does not satisfy its group's contract."""


class RestartError(SpheralError):
    """A restart file is missing, truncated, corrupted, or does not match the running problem."""


class SceneError(SpheralError):
    """A scene (built-in, plugin or TOML file) is invalid."""


class ParallelError(SpheralError):
    """An MPI operation failed or ranks disagree."""


class SpheralWarning(UserWarning):
    """Base class of the warnings spheral issues (a :class:`UserWarning`, so the standard
    ``warnings`` filters apply)."""
