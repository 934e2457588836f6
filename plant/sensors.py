"""Force/torque sensor and joint encoders. Defaults: ideal (no bias, noise, filter, quantisation)."""

import copy
import math
from dataclasses import dataclass

import numpy as np

from .errors import PlantError

__all__ = ["SensorParams", "ForceTorqueSensor", "Encoder"]


@dataclass(frozen=True)
class SensorParams:
    """Sensor imperfections.

    ft_bias : constant offset added to the wrench [fx fy fz mx my mz] (N, N m)
    ft_noise_std : standard deviation of white Gaussian noise on each wrench component
    ft_cutoff_hz : first-order low-pass cut-off (0 = no filter)
    encoder_counts_per_rev : encoder resolution (0 = no quantisation)
    seed : noise generator seed
    """

    ft_bias: tuple = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    ft_noise_std: float = 0.0
    ft_cutoff_hz: float = 0.0
    encoder_counts_per_rev: int = 0
    seed: int = 0

    def __post_init__(self):
        b = np.asarray(self.ft_bias, dtype=float)
        if b.shape != (6,) or not np.all(np.isfinite(b)):
            raise PlantError(f"ft_bias must be 6 finite numbers, got {self.ft_bias!r}")
        object.__setattr__(self, "ft_bias", tuple(float(x) for x in b))
        for name in ("ft_noise_std", "ft_cutoff_hz"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise PlantError(f"{name} must be a finite number >= 0, got {v!r}")
        c = self.encoder_counts_per_rev
        if not (isinstance(c, (int, np.integer)) and c >= 0):
            raise PlantError(f"encoder_counts_per_rev must be an integer >= 0, got {c!r}")


class ForceTorqueSensor:
    """measured = lowpass(true + bias + noise).

    The low-pass is first order with time constant 1/(2 pi fc), discretised exactly for an
    input held over each step dt: y <- y + (1 - exp(-2 pi fc dt)) (x - y). The filter starts at
    the first sample (no start-up transient).
    """

    def __init__(self, params=None):
        self.params = SensorParams() if params is None else params
        self._bias = np.asarray(self.params.ft_bias, dtype=float)
        self._rng = np.random.Generator(np.random.PCG64(self.params.seed))
        self._y = None
        self.ideal = (not np.any(self._bias) and self.params.ft_noise_std == 0
                      and self.params.ft_cutoff_hz == 0)

    def measure(self, wrench, dt):
        """Update with the true wrench at the end of a step of length dt; return the reading."""
        if self.ideal:
            # one copy, kept and returned: an ideal sensor never reads _y back (only
            # get_state copies it), so the reading need not be a second copy (hot path)
            self._y = np.array(wrench, dtype=float)
            return self._y
        x = np.asarray(wrench, dtype=float) + self._bias
        if self.params.ft_noise_std > 0:
            x = x + self.params.ft_noise_std * self._rng.standard_normal(6)
        if self._y is None or self.params.ft_cutoff_hz == 0 or dt <= 0:
            self._y = x
        else:
            alpha = 1.0 - math.exp(-2.0 * math.pi * self.params.ft_cutoff_hz * dt)
            self._y = self._y + alpha * (x - self._y)  # y[n+1] = y[n] + alpha (x - y[n])
        return self._y.copy()

    def get_state(self):
        return {"y": None if self._y is None else self._y.copy(),
                "rng": copy.deepcopy(self._rng.bit_generator.state)}

    def set_state(self, state):
        self._y = None if state["y"] is None else np.array(state["y"], dtype=float)
        self._rng.bit_generator.state = copy.deepcopy(state["rng"])


class Encoder:
    """q_measured = round(q / r) r with r = 2 pi / counts (identity when counts = 0)."""

    def __init__(self, params=None):
        self.params = SensorParams() if params is None else params
        c = self.params.encoder_counts_per_rev
        self.resolution = 2.0 * math.pi / c if c else 0.0

    def measure(self, q):
        if not self.resolution:
            return np.array(q, dtype=float)
        return np.round(np.asarray(q, dtype=float) / self.resolution) * self.resolution
