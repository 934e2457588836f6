"""The paper's own numbers (section V), quoted: the one place they are written.

Everything else in the reproduction is computed; these appear in the report only in columns
and sentences labelled "paper (quoted)". Units as the paper gives them.
"""
from __future__ import annotations

__all__ = ["PAPER"]

PAPER = {
    # section V-A, Figs. 7-12: Theorem 1, single arm with a ball tip on a rigid surface
    "T1_kappa": {"theory": 0.5, "experiment": 0.8, "figures": (0.9, 1.0, 2.0)},
    "T1_diagonal": {"theory": (36.0, 1.3), "experiment": (23.0, 0.8),
                    "figures": ((23.0, 0.8), (36.0, 1.3), (50.0, 1.8))},
    # section V-B, Figs. 13-18: Theorem 2, two arms and a clamped rod
    "T2_kappa": {"theory": 0.5, "experiment": 0.9, "figures": (0.9, 1.0, 2.0)},
    "T2_diagonal": {"theory": (18.0, 0.6), "experiment": (11.0, 0.4),
                    "figures": ((11.0, 0.4), (18.0, 0.6), (37.0, 1.3))},
    # section V-C, Figs. 19-22: position and orientation errors below these, internal force
    # within +- this band
    "tracking": {"position_mm": 1.0, "orientation_deg": 1.0, "force_band_pct": 20.0},
    # section V: B = 62.9 M, K = 631 M; D_bar = diag(2.57 6.79 1.16 0.2 0.19 0.18) with the first
    # element halved "based on experimental data"; 5 ms sample period
    "setup": {"b_ratio": 62.9, "k_ratio": 631.0, "D_bar": (2.57, 6.79, 1.16, 0.2, 0.19, 0.18),
              "D_bar_first_factor": 0.5, "sample_period": 0.005},
}
