"""SignalSource FMU: a time-varying input for the other FMUs (a set-point, a desired wrench).

Seven outputs y[1..7] (enough for a pose: connect y[1:6] to a wrench input such as
``arm1.xi``, y[1:7] to ``arm1.setpoint``), each a function of time only::

    constant:  y_i(t) = offset_i
    step:      y_i(t) = offset_i + amplitude_i * [t >= t_start]
    ramp:      y_i(t) = offset_i + amplitude_i * clip((t - t_start) / duration, 0, 1)
    sine:      y_i(t) = offset_i + amplitude_i * sin(2 pi frequency (t - t_start) + phase)   (t >= t_start)
               y_i(t) = offset_i                                                            (t <  t_start)
    table:     piecewise-linear interpolation of the rows of ``table`` (CSV text: a time
               column, then one column per output from y[1]; held before the first row and
               after the last; a time given twice is a step, the later row from that time on;
               outputs without a column are offset_i)

y(t_k) is the value at the communication point t_k: in initialization mode at the start
time of fmi2SetupExperiment, after fmi2DoStep(t_k, h) at t_k + h.  The outputs depend on no
input, so the source can stand anywhere in a master's order.

The ``table`` text is the same layout as fmpy's ``--input-file`` CSV (a header row naming
the columns, then one row per time point, comma separated); rifi's scenario loader fills it
from a CSV file (``table_file``, relative to the scenario) so that an exported SSP carries the
data inline.
"""

from __future__ import annotations

import math
from bisect import bisect_right
from dataclasses import dataclass

from fmus._table import TableSlave, Var
from fmus.errors import FmuError

__all__ = ["SignalSource", "Signal", "parse_table", "SHAPES", "N_OUTPUTS"]

N_OUTPUTS = 7
SHAPES = ("constant", "step", "ramp", "sine", "table")
#: rows of a table: 1e5 time points x 8 columns is ~6 MB of floats, read once at start
MAX_TABLE_ROWS = 100_000


def parse_table(text: str):
    """(times, rows) of a table's CSV text: finite times that never decrease (a time given twice
    is a step: the later row holds from that time on, as in fmpy's input files), each row at
    most N_OUTPUTS values.  A first row that is not numeric is the header (skipped)."""
    times, rows = [], []
    for n, line in enumerate(text.strip().splitlines(), start=1):
        cells = [c.strip() for c in line.split(",")]
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        try:
            vals = [float(c) for c in cells]
        except ValueError:
            if not times and n == 1:
                continue                      # the header
            raise FmuError(f"table row {n}: {line!r} is not a row of numbers") from None
        if len(vals) < 2 or len(vals) > N_OUTPUTS + 1:
            raise FmuError(f"table row {n}: a time and 1..{N_OUTPUTS} values, got {len(vals)} cells")
        if not all(math.isfinite(v) for v in vals):
            raise FmuError(f"table row {n}: {line!r} has a value that is not finite")
        if times and vals[0] < times[-1]:
            raise FmuError(f"table row {n}: time {vals[0]!r} is before the previous row's {times[-1]!r}")
        if rows and len(vals) - 1 != len(rows[0]):
            raise FmuError(f"table row {n}: {len(vals) - 1} values, the first row has {len(rows[0])}")
        times.append(vals[0])
        rows.append(vals[1:])
        if len(times) > MAX_TABLE_ROWS:
            raise FmuError(f"table: more than {MAX_TABLE_ROWS} rows")
    if not times:
        raise FmuError("table: no rows (shape = 'table' needs at least one)")
    return times, rows


@dataclass(frozen=True)
class Signal:
    """The source's function of time (module docstring)."""

    shape: str = "constant"
    offset: tuple = (0.0,) * N_OUTPUTS
    amplitude: tuple = (0.0,) * N_OUTPUTS
    t_start: float = 0.0
    duration: float = 1.0
    frequency: float = 1.0
    phase: float = 0.0
    table: str = ""

    def __post_init__(self):
        if self.shape not in SHAPES:
            raise FmuError(f"shape = {self.shape!r} is not one of {', '.join(SHAPES)}")
        if self.shape == "table":
            object.__setattr__(self, "_rows", parse_table(self.table))

    def at(self, t: float) -> list:
        """y(t), N_OUTPUTS floats."""
        off, amp, s = self.offset, self.amplitude, self.shape
        if s == "table":
            return self._interpolate(t)
        if s == "constant":
            w = 0.0
        elif s == "step":
            w = 1.0 if t >= self.t_start else 0.0
        elif s == "ramp":
            w = min(max((t - self.t_start) / self.duration, 0.0), 1.0)
        elif t < self.t_start:       # sine, before its start
            w = 0.0
        else:
            w = math.sin(2.0 * math.pi * self.frequency * (t - self.t_start) + self.phase)
        return [o + a * w for o, a in zip(off, amp)]

    def _interpolate(self, t):
        times, rows = self._rows
        j = bisect_right(times, t)
        if j == 0:
            vals = rows[0]
        elif j == len(times):
            vals = rows[-1]
        else:
            t0, t1 = times[j - 1], times[j]
            a = (t - t0) / (t1 - t0)
            vals = [v0 + a * (v1 - v0) for v0, v1 in zip(rows[j - 1], rows[j])]
        return list(vals) + list(self.offset[len(vals):])


_D = Signal()


class SignalSource(TableSlave):
    """y(t) of the module docstring at every communication point."""

    VARIABLES = (
        Var("shape", "String", "parameter", "fixed", "", "the signal: " + ", ".join(f"'{s}'" for s in SHAPES),
            _D.shape),
        Var("offset", "Real", "parameter", "fixed", "", "value without the signal (the unit of "
            "the input it feeds)", list(_D.offset), N_OUTPUTS),
        Var("amplitude", "Real", "parameter", "fixed", "", "height of the step or ramp, amplitude "
            "of the sine (the unit of the input it feeds)", list(_D.amplitude), N_OUTPUTS),
        Var("t_start", "Real", "parameter", "fixed", "s", "when the step, ramp or sine starts",
            _D.t_start),
        Var("duration", "Real", "parameter", "fixed", "s", "rise time of the ramp", _D.duration,
            min=0.0, min_exclusive=True),
        Var("frequency", "Real", "parameter", "fixed", "Hz", "frequency of the sine", _D.frequency,
            min=0.0),
        Var("phase", "Real", "parameter", "fixed", "rad", "phase of the sine at t_start", _D.phase),
        Var("table", "String", "parameter", "fixed", "", "shape 'table': CSV text, a time column "
            "(s) and one column per output from y[1] (fmpy's input-file layout)", _D.table),
        Var("y", "Real", "output", "discrete", "", "the signal at the communication point (the "
            "unit of the input it feeds)",
            size=N_OUTPUTS, depends=(), group="y"),
    )
    MODEL_OPTIONS = dict(TableSlave.MODEL_OPTIONS, canHandleVariableCommunicationStepSize=True)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self._y = self._lay.where["y"]
        self._t0 = self._t = 0.0
        self._h0 = None      # the first step size: the grid t_0 + k h_0 of a fixed-step host

    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        super().setup_experiment(start_time, stop_time, tolerance)
        self._t0 = self._t = float(start_time)

    def _make_core(self):
        v = self.value
        return Signal(shape=v("shape"), offset=tuple(v("offset")), amplitude=tuple(v("amplitude")),
                      t_start=v("t_start"), duration=v("duration"), frequency=v("frequency"),
                      phase=v("phase"), table=v("table"))

    def _refresh(self, group):
        self._rv[self._y] = self._ensure_core().at(self._t)

    def _step(self, current_time, step_size):
        # the end of this step, on the grid t_0 + k h_0 when it lies there: a fixed-step host
        # then gets the master's t_0 + k h whatever time it adds up (fmpy passes h as a
        # difference of times, 0.00500000000000012; libcosim counts nanoseconds), and a
        # variable-step host its own times
        t = current_time + step_size
        h0 = self._h0 = self._h0 or step_size
        k = round((t - self._t0) / h0)
        grid = self._t0 + k * h0
        self._t = grid if abs(grid - t) <= 1e-9 * h0 else t
        self._stale.add("y")
        return True

    def _extra_state(self):
        return self._t0, self._t, self._h0

    def _restore_extra(self, extra):
        self._t0, self._t, self._h0 = extra
