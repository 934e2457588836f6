"""Exception classes of the co-simulation package (one module, builtin bases)."""

__all__ = ["ReviewError", "ScenarioError", "AlgebraicLoopError", "FMUError", "BoundError", "OutputError",
           "DiskFullError", "FMUParameterError"]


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
            msg += f", got {shown(got)}"
        if hint:
            msg += f" (did you mean {shown(hint)}?)"
        super().__init__(one_line(msg))


#: the longest value an error message quotes in full (characters of its repr)
SHOWN_CHARS = 200


def shown(value) -> str:
    """repr(value) for a message: cut after SHOWN_CHARS characters (with the length), an
    integer too long for Python to print by its size in bits."""
    try:
        text = repr(value)
    except ValueError:              # an int of more than sys.get_int_max_str_digits() digits
        return f"an integer of {value.bit_length()} bits"
    if len(text) > SHOWN_CHARS:
        text = f"{text[:SHOWN_CHARS - 40]}... ({len(text)} characters)"
    return text


def one_line(text: str) -> str:
    """text with every character that is not printable (newlines, NUL, escapes) written as
    its escape sequence: a message is one line whatever a file's keys hold."""
    if text.isprintable():
        return text
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in text)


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
        # pythonfmu's own report of the Python exception the FMU has already logged says
        # nothing more ("Fatal py exception encountered: [...] PyObject_CallMethod / unknown
        # error"): left out of the message, kept in .raw_log
        self.raw_log = list(log)
        self.log = [m for m in log if not m.startswith("Fatal py exception encountered")]
        label = self.STATUS[status] if 0 <= status < len(self.STATUS) else "illegal status"
        msg = f"{instance}: {function} returned {status} ({label})"
        if self.log:
            msg += ": " + " | ".join(self.log[-5:])
        super().__init__(msg)


class FMUParameterError(ScenarioError, FMUError):
    """An FMU refused a scenario's values while starting: names the file, the key, the reason.
    Both a bad input (ScenarioError, exit 2) and the FMUError it comes from."""

    def __init__(self, file, key, error):
        self.file, self.key, self.error = str(file), key, error
        self.expected, self.got, self.hint = "values the FMU accepts", None, None
        self.instance, self.function, self.status = error.instance, error.function, error.status
        self.log, self.raw_log = error.log, error.raw_log
        reason = " | ".join(_strip(m, error.instance, error.function) for m in error.log) \
            or f"status {error.status}"
        ValueError.__init__(self, one_line(f"{self.file}: {key}: refused by the FMU at "
                                           f"{error.function}: {reason}"))


def _strip(message, instance, function):
    """'arm1: fmi2ExitInitializationMode: M_full must ...' -> 'M_full must ...'."""
    for prefix in (f"{instance}: ", f"{function}: "):
        if message.startswith(prefix):
            message = message[len(prefix):]
    return message.strip()


class BoundError(ValueError):
    """Bad bisection input: a bracket that does not bracket, a bad tolerance."""


class OutputError(ValueError):
    """A bad output path (found before any FMU starts): names the path and what was expected."""

    def __init__(self, path, expected):
        self.path = str(path)
        self.expected = expected
        super().__init__(f"{self.path}: expected {expected}")


class DiskFullError(OutputError):
    """No space left (ENOSPC, EDQUOT) on the device of an output path: nothing there replaced."""

    def __init__(self, path):
        self.path = str(path)
        self.expected = "room on its device"
        ValueError.__init__(self, f"no space left on the device of {self.path} (nothing "
                                  "replaced: a previous file there is kept)")


class ReviewError(ValueError):
    """A log cannot be reviewed: the message names the file and what is wrong."""
