"""Warnings issued by the integrators.

They are :class:`UserWarning` subclasses, so the standard ``warnings`` filters apply
(``-W error::spheral.integrators.TimeStepWarning`` turns them into errors).
"""

from ..errors import SpheralWarning

__all__ = ["SpheralWarning", "TimeStepWarning"]


class TimeStepWarning(SpheralWarning):
    """A step was taken without the time-step check after repeated rejections.

    The message names the package (and its reason) whose vote kept rejecting the step.
    """
