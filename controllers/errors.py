"""Exceptions and warnings of the controllers package (one module, as the contract asks)."""

__all__ = ["ControllerError", "ControllerWarning"]


class ControllerError(ValueError):
    """Bad controller input or parameter; the message names the quantity and its value."""


class ControllerWarning(UserWarning):
    """A parameter outside a recommended bound (e.g. alpha >= 2 rho, section II-B)."""
