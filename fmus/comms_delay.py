"""CommsDelay FMU: y = u delayed by ``delay_samples`` communication steps.

One instance (``link``) carries both peer bundles: u[1..13] = arm 1's share_wrench[1..6] +
share_ee_pose[1..7], u[14..26] = arm 2's.  At communication point t_k::

    y(t_k) = u(t_{k-N})         for k >= N
    y(t_k) = u at the end of initialization mode   for k < N   (buffer pre-filled)

so in initialization mode y follows u for every N (y(t_0) = u(t_0)): a host that propagates
initial values through the link (rifi, OSP libcosim) starts the peers from the real data.

N = 0 is direct feedthrough (y = u, read lazily after u is set).

Dependencies.  modelDescription.xml is static but N is a parameter, so the XML declares the
conservative structure y[i] <- u[i], true for every N (a superset is always legal in
FMI 2.0: it only orders the master's propagation).  For N >= 1 the real structure is "no
dependency"; the XML says so in a vendor annotation
``<VendorAnnotations><Tool name="rifi"><DirectFeedthrough parameter="delay_samples"
whenEqual="0"/></Tool></VendorAnnotations>``: a master that knows it may drop the u -> y
edges when delay_samples >= 1, which lets a delay of N >= 1 break an algebraic loop.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

from fmus._table import POSE_LABELS, POSE_UNITS, WRENCH_LABELS, WRENCH_UNITS, TableSlave, Var
from fmus.errors import FmuError

__all__ = ["CommsDelay", "CommsDelayParams"]

N_SIGNALS = 26
_UNITS = (WRENCH_UNITS + POSE_UNITS) * 2
_LABELS = tuple(f"arm {a} share_{'wrench' if k < 6 else 'ee_pose'} "
                f"{(WRENCH_LABELS + POSE_LABELS)[k]}" for a in (1, 2) for k in range(13))


@dataclass(frozen=True)
class CommsDelayParams:
    """Parameters of the delay line."""

    delay_samples: int = 0

    def __post_init__(self):
        if int(self.delay_samples) != self.delay_samples or self.delay_samples < 0:
            raise FmuError(f"delay_samples = {self.delay_samples} must be an integer >= 0")


_DEFAULTS = CommsDelayParams()


#: The delay line holds N lists of 26 floats, about 270 bytes a sample: 1e5 samples (500 s at
#: 200 Hz) is ~27 MB.  A larger N is refused when the scenario is loaded (modelDescription max).
MAX_DELAY_SAMPLES = 100_000


class CommsDelay(TableSlave):
    """Delays a bundle of 26 signals by delay_samples communication steps (0 allowed)."""

    VARIABLES = (
        Var("delay_samples", "Integer", "parameter", "fixed", "samples",
            "delay N in communication steps (0: direct feedthrough)", _DEFAULTS.delay_samples,
            min=0, max=MAX_DELAY_SAMPLES),
        Var("u", "Real", "input", "continuous", _UNITS, "signals entering the link",
            [0.0] * N_SIGNALS, N_SIGNALS, labels=_LABELS),
        Var("y", "Real", "output", "discrete", _UNITS, "signals leaving the link: u delayed by N samples",
            size=N_SIGNALS, labels=_LABELS, depends=("u",), elementwise=True, group="y"),
    )
    MODEL_OPTIONS = dict(TableSlave.MODEL_OPTIONS, canHandleVariableCommunicationStepSize=False)
    VENDOR_ANNOTATION = {"DirectFeedthrough": {"parameter": "delay_samples", "whenEqual": "0"}}

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self._u = self._lay.where["u"]
        self._y = self._lay.where["y"]
        self._buffer = deque()          # [u_{k-N}, ..., u_{k-1}] at t_k

    def _make_core(self):
        return CommsDelayParams(delay_samples=self.value("delay_samples"))

    def _after_init(self):
        n = self._core.delay_samples
        u0 = self._rv[self._u]
        self._buffer = deque([list(u0) for _ in range(n)])
        if n:
            self._rv[self._y] = u0

    def _refresh(self, group):
        self._ensure_core()
        if self._core.delay_samples == 0 or not self._initialized:
            # N = 0: y(t_k) = u(t_k).  Initialization mode, any N: the line will be pre-filled
            # with u, so y(t_0) = u: a host that propagates initial values sees them through
            self._rv[self._y] = self._rv[self._u]

    def _step(self, current_time, step_size):
        if self._core.delay_samples:
            buf = self._buffer
            buf.append(self._rv[self._u])               # slice: a copy of u(t_k)
            buf.popleft()                               # drop u(t_{k-N})
            self._rv[self._y] = buf[0]                  # y(t_{k+1}) = u(t_{k+1-N})
        return True

    # the params object has no mutable state: the delay line is the adapter's own state
    def _extra_state(self):
        return [list(u) for u in self._buffer]

    def _restore_extra(self, extra):
        self._buffer = deque(list(u) for u in (extra or ()))
