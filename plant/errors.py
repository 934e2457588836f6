"""Exceptions of the plant package (one module, subclassing builtins)."""

__all__ = ["PlantError"]


class PlantError(ValueError):
    """Bad plant parameter or input, unreachable pose, or a step that would produce NaN.

    The message names the parameter and the offending value.
    """
