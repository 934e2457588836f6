"""Exception classes of the FMU adapters (one module per package)."""

__all__ = ["FmuError"]


class FmuError(ValueError):
    """A bad parameter, input or call sequence seen by an FMU adapter.

    The message names the instance, the variable and the value.
    """
