"""Warnings issued by the integrators.

They are :class:`UserWarning` subclasses, so the standard ``warnings`` filters apply:
``warnings.simplefilter("error", spheral.TimeStepWarning)`` turns them into errors (the
interpreter's ``-W`` option cannot name them: it resolves categories before spheral is
imported), as does pytest's ``-W error::spheral.TimeStepWarning``.
"""

from ..errors import SpheralWarning

__all__ = ["SpheralWarning", "TimeStepWarning"]


class TimeStepWarning(SpheralWarning):
    """A step was taken without the time-step check after repeated rejections.

    The message names the package (and its reason) whose vote kept rejecting the step.
    """
