"""Exception classes of the co-simulation package (one module, builtin bases)."""

__all__ = ["ScenarioError", "AlgebraicLoopError", "FMUError", "BoundError"]


class ScenarioError(ValueError):
    """A scenario is invalid: names the file, the key path and what was expected."""

    def __init__(self, file, key, expected, got=None, hint=None):
        self.file = str(file)
        self.key = key
        self.expected = expected
        self.got = got
        self.hint = hint
        msg = f"{self.file}: {key}: expected {expected}"
        if got is not None:
            msg += f", got {got!r}"
        if hint:
            msg += f" (did you mean {hint!r}?)"
        super().__init__(msg)


class AlgebraicLoopError(ScenarioError):
    """A cycle of direct feedthrough among the connections (never iterated)."""

    def __init__(self, file, cycle):
        self.cycle = list(cycle)
        super().__init__(
            file, "connections",
            "no cycle of direct feedthrough (algebraic loop): "
            + " -> ".join(self.cycle))


class FMUError(RuntimeError):
    """An FMI call failed; names the instance, the function, the status and the FMU's log."""

    STATUS = ["ok", "warning", "discard", "error", "fatal", "pending"]

    def __init__(self, instance, function, status, log=()):
        self.instance = instance
        self.function = function
        self.status = status
        self.log = list(log)
        label = self.STATUS[status] if 0 <= status < len(self.STATUS) else "illegal status"
        msg = f"{instance}: {function} returned {status} ({label})"
        if self.log:
            msg += ": " + " | ".join(self.log[-5:])
        super().__init__(msg)


class BoundError(ValueError):
    """Bad bisection input: a bracket that does not bracket, a bad tolerance."""
