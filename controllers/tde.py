"""Time-delay estimation of a manipulator's nonlinear dynamics (section II-A, eq. 8).

The robot model is split as tau = D_bar qdd + H (eq. 2) and H is estimated from the
previous sample (lambda = one sample period h):

    H_hat(t_k) = tau(t_{k-1}) - D_bar qdd(t_{k-1})                       # eq. 8

Finite differences (encoder positions only, no filter):

* velocity, first-order backward difference, available at t_k:
      qd_k = (q_k - q_{k-1}) / h
* acceleration at t_{k-1}, second-order central difference, available at t_k:
      qdd_{k-1} = (q_k - 2 q_{k-1} + q_{k-2}) / h^2

No low-pass filter is applied: any encoder quantisation is amplified by 1/h^2 exactly as
in the paper's implementation ([12]); a filter would add delay to eq. 8 and change the
loop that Theorems 1 and 2 analyse.

With the torque held over each sample (zero-order hold) the central difference is the mean
of the last two interval accelerations, qdd_{k-1} = (a_{k-1} + a_{k-2}) / 2. The sampled
estimation error e_k = H_hat_k - H of a joint-space double integrator therefore obeys

    e_k = e_{k-1} - D_bar D^-1 (e_{k-1} + e_{k-2}) / 2

instead of the one-step form of eq. 23. Per eigenvalue g of D_bar D^-1 the roots of
z^2 - (1 - g/2) z + g/2 lie inside the unit circle iff 0 < g < 2 (Jury): the same
condition as eq. 23 (0 < alpha < 2 rho for D_bar = alpha I), with a different rate
(tests/test_tde.py checks the recursion exactly).

Start-up (no spikes): before two past samples exist the history is taken to be at rest,
q_{-1} = q_{-2} = q_0, so qd_0 = 0 and qdd_{-1} = 0, and the torque held before the first
sample is the parameter ``tau_initial``:

    H_hat_0 = tau_initial

The paper does not say how its controller started. ``tau_initial = 0`` (the default here) is
the bare start of eq. 8: a start transient governed by eq. 23 (the arm sags for a few samples
while H_hat converges). A caller that knows the torque the plant held before t_0 (the gravity
holding torque g(q_0), or the torque that produced the initial contact wrench) can pass it, and
then H_hat_0 = H(t_{-1}) and there is no transient at all. The ArmController's default
(controllers/impedance.py, ``tde_start = "static"``) sets H_hat_0 = g(q_0) + J^T f_0 from the
nominal model, once.
"""

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from controllers.errors import ControllerError

__all__ = ["TimeDelayEstimator", "TDEState", "TDEEstimate"]


class TDEEstimate(NamedTuple):
    """What eq. 8 gives at sample k (nothing here changes the estimator)."""

    H_hat: np.ndarray      # (6,) estimate of H(t_k), eq. 8
    qd: np.ndarray         # (6,) backward-difference joint velocity at t_k
    qdd_prev: np.ndarray   # (6,) central-difference joint acceleration at t_{k-1}


@dataclass(frozen=True)
class TDEState:
    """Complete history of the estimator (q_{k-1}, q_{k-2}, tau_{k-1}); None = not yet filled."""

    q_prev: np.ndarray | None
    q_prev2: np.ndarray | None
    tau_prev: np.ndarray


def _vector(name, value, n):
    a = np.array(value, dtype=float)
    if a.shape != (n,):
        raise ControllerError(f"{name} must have shape ({n},), got {np.shape(value)}")
    if not np.all(np.isfinite(a)):
        raise ControllerError(f"{name} must be finite, got {a}")
    return a


class TimeDelayEstimator:
    """H_hat(t_k) = tau(t_{k-1}) - D_bar qdd(t_{k-1})  (eq. 8), for one arm.

    Parameters
    ----------
    D_bar : (n,) diagonal or (n, n) matrix
        The constant inertia of eq. 2 (section II-C).
    sample_period : float
        h = lambda, in s.
    tau_initial : (n,), optional
        Torque assumed held before the first sample (default zeros, the paper's start).
    """

    def __init__(self, D_bar, sample_period, tau_initial=None):
        D_bar = np.array(D_bar, dtype=float)
        if D_bar.ndim == 1:
            D_bar = np.diag(D_bar)
        n = D_bar.shape[0]
        if D_bar.shape != (n, n) or n == 0:
            raise ControllerError(f"D_bar must be (n,) or (n, n), got shape {D_bar.shape}")
        if not np.all(np.isfinite(D_bar)):
            raise ControllerError(f"D_bar must be finite, got {D_bar}")
        if not (np.isfinite(sample_period) and sample_period > 0):
            raise ControllerError(f"sample_period must be > 0, got {sample_period}")
        self.n = n
        self.D_bar = D_bar
        diag = np.diag(D_bar)
        self._D_diag = diag if np.array_equal(np.diag(diag), D_bar) else None   # fast path
        self.h = float(sample_period)
        self._inv_h = 1.0 / self.h
        self._inv_h2 = 1.0 / (self.h * self.h)
        self._Dh2 = None if self._D_diag is None else self._D_diag * self._inv_h2
        # 1/h in every element: x * (1/h) as an array product, the same numbers as times the
        # float without numpy's conversion of a Python scalar at each call (~0.3 us)
        self._inv_h_n = np.full(n, self._inv_h)
        self.tau_initial = (np.zeros(n) if tau_initial is None
                            else _vector("tau_initial", tau_initial, n))
        self.reset()

    def reset(self):
        """Forget the history: the next sample is sample 0 (history at rest, tau_initial)."""
        self._q1 = None                       # q_{k-1}
        self._q2 = None                       # q_{k-2}
        self._tau1 = self.tau_initial.copy()  # tau_{k-1}
        self._c = None                        # q_{k-2} - 2 q_{k-1}

    def _second_difference(self, q):
        """q_k - 2 q_{k-1} + q_{k-2} as q_k + c: c is exactly -q when the arm rests, so a
        resting arm gets qdd = 0 and H_hat = tau_{k-1} to the bit (zero at the first sample)."""
        return q * 0.0 if self._c is None else q + self._c

    def estimate(self, q):
        """Eq. 8 at the current sample from q_k; side-effect free."""
        qdd_prev = self._second_difference(q) * self._inv_h2   # central difference at t_{k-1}
        Dq = self._D_diag * qdd_prev if self._D_diag is not None else self.D_bar @ qdd_prev
        H_hat = self._tau1 - Dq                      # eq. 8
        return TDEEstimate(H_hat, self.velocity(q), qdd_prev)

    def velocity(self, q):
        """qd_k = (q_k - q_{k-1}) / h, the backward difference (zero at the first sample)."""
        return (q - (q if self._q1 is None else self._q1)) * self._inv_h

    def velocity_and_estimate(self, q):
        """(qd_k, H_hat_k): :meth:`estimate` without forming qdd_{k-1} on the diagonal path.

        The hot path (from the third sample on, D_bar diagonal): _second_difference and
        velocity inline, 1/h as an array (the same products)."""
        c = self._c
        if c is not None and self._Dh2 is not None:
            qd = (q - self._q1) * self._inv_h_n                  # backward difference
            return qd, self._tau1 - self._Dh2 * (q + c)          # eq. 8, D_bar qdd = (D_bar/h^2) s
        s, qd = self._second_difference(q), self.velocity(q)
        if self._Dh2 is not None:                    # D_bar qdd_{k-1} = (D_bar / h^2) s
            return qd, self._tau1 - self._Dh2 * s    # eq. 8
        return qd, self._tau1 - self.D_bar @ (s * self._inv_h2)   # eq. 8

    def update(self, q, tau, own=False):
        """Advance one sample: q_k and the torque tau_k actually applied become history.

        ``own=True``: q and tau are float arrays of shape (n,) that nobody else keeps or
        changes (the controller's own per-sample arrays): they are kept without a copy."""
        q1 = self._q1
        if own:
            self._q1, self._tau1 = q, tau
        else:
            self._q1, self._tau1 = np.array(q, dtype=float), np.array(tau, dtype=float)
        self._q2 = self._q1.copy() if q1 is None else q1
        q1 = self._q1
        self._c = self._q2 - (q1 + q1)   # q_{k-2} - 2 q_{k-1} (2 q is q + q exactly)

    def history(self):
        """(q_{k-1}, q_{k-2}, c, tau_{k-1}) as they are (c = q_{k-2} - 2 q_{k-1}), or None before
        the first update: what the compiled law (controllers/native) takes over."""
        if self._c is None:
            return None
        return self._q1, self._q2, self._c, self._tau1

    def set_history(self, q1, q2, c, tau1):
        """The history handed back by the compiled law (sequences of n floats each)."""
        self._q1, self._q2, self._c, self._tau1 = (np.array(x, dtype=float) for x in (q1, q2, c, tau1))

    def get_state(self):
        """A copy of the whole history."""
        c = (lambda a: None if a is None else a.copy())
        return TDEState(c(self._q1), c(self._q2), self._tau1.copy())

    def set_state(self, state):
        """Restore a history from get_state()."""
        if not isinstance(state, TDEState):
            raise ControllerError(f"state must be a TDEState, got {type(state).__name__}")
        c = (lambda a: None if a is None else np.array(a, dtype=float))
        self._q1, self._q2, self._tau1 = c(state.q_prev), c(state.q_prev2), c(state.tau_prev)
        self._c = None if self._q1 is None else self._q2 - 2.0 * self._q1
