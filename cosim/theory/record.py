"""The theory's records: what ``rifi theory`` predicts for a scenario, typed.

One class per model (the record's ``model``): :class:`RigidPrediction` (Theorems 1 and 2, eqs.
28 and 37), :class:`CompliantPrediction` (the sampled linearisation of the single arm on the
compliant surface, controllers.stability.contact_loop_model), :class:`NumericalPrediction` (the
exact linearisation of one macro step of the simulated loop, cosim.theory.linearise), and
:class:`Unavailable` where none applies.  Every record has ``as_dict()``, the JSON the MCAP
``theory`` metadata and ``rifi theory --json`` hold (docs/theory.md), and :func:`from_dict`
reads that JSON back (a log's record) into the same class.  The bounds beside the runs of
``rifi reproduce`` are :class:`ContactBound` (the linearised contact's least kappa or scale)
and :class:`ExactBound` (the exact linearisation's radius crossing 1).
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import ClassVar

__all__ = ["ArmSetup", "Bound", "DiagonalBound", "Prediction", "RigidPrediction",
           "CompliantPrediction", "NumericalPrediction", "Unavailable", "Segment", "ContactBound",
           "ExactBound", "ConfigurationBound", "from_dict", "plain"]


def plain(v):
    """JSON-ready data of a record's value: records to dicts without their unset (None) fields."""
    if hasattr(v, "as_dict"):
        return v.as_dict()
    if isinstance(v, dict):
        return {k: plain(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [plain(x) for x in v]
    return v


class _Record:
    """as_dict(): the fields that are set, in declaration order, records nested as dicts."""

    def as_dict(self) -> dict:
        return {f.name: plain(getattr(self, f.name)) for f in fields(self)
                if getattr(self, f.name) is not None}

    @classmethod
    def from_dict(cls, d: dict):
        """The record of its as_dict() (keys it does not have are ignored: older logs)."""
        names = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in cls._nested(dict(d)).items() if k in names})

    @classmethod
    def _nested(cls, d: dict) -> dict:
        """d with its nested records parsed (none here)."""
        return d


@dataclass(frozen=True)
class ArmSetup(_Record):
    """One arm's impedance as the prediction took it, and (closed forms) its pose and D_bar."""

    impedance_form: str
    kappa: float | None = None
    m_trans: float | None = None
    m_rot: float | None = None
    q: list | None = None          # rad, the configuration the Jacobian is taken at
    D_bar: list | None = None      # kg m^2, eq. 8's constant inertia estimate (diagonal)


@dataclass(frozen=True)
class DiagonalBound(_Record):
    """The least scale s of M = s diag(m_trans I3, m_rot I3) along ray (m_trans, m_rot)."""

    ray: list
    scale: float
    m_trans: float
    m_rot: float

    @classmethod
    def along(cls, ray, s):
        return cls(ray=list(ray), scale=s, m_trans=s * ray[0], m_rot=s * ray[1])


@dataclass(frozen=True)
class Bound(_Record):
    """The bound in the scenario's own impedance form: kappa*, or the scale s along its ray
    (a full M has no one-number bound: form only)."""

    form: str
    kappa: float | None = None
    scale: float | None = None
    ray: list | None = None

    @classmethod
    def of(cls, form, kappa=None, diagonal: DiagonalBound | None = None):
        if form == "kappa":
            return cls(form, kappa=kappa)
        if form == "diagonal":
            return cls(form, scale=diagonal.scale, ray=list(diagonal.ray))
        return cls(form)

    @property
    def value(self):
        """kappa* or s (None for a full M)."""
        return self.kappa if self.form == "kappa" else self.scale


@dataclass(frozen=True, kw_only=True)
class Prediction(_Record):
    """What every available prediction has: the set-up, the spectral radius at the scenario's
    own M with its verdict, and the bounds (kappa*, the diagonal scale, the one in its form)."""

    available: ClassVar[bool] = True
    model: ClassVar[str]
    rigid_theory: ClassVar[bool]
    theorem: int
    algorithm: str
    delays: dict                    # arm -> {"loop", "sensor", "torque", "peer"} samples
    extra_delay: int                # e: samples beyond the paper's one (eqs. 27, 31)
    arms: dict                      # arm -> ArmSetup
    spectral_radius: float
    stable: bool
    bound: Bound
    kappa_bound: float | None = None
    diagonal_bound: DiagonalBound | None = None
    note: str | None = None

    def as_dict(self) -> dict:
        return {"available": True, "rigid_theory": self.rigid_theory, "model": self.model,
                **super().as_dict()}

    @classmethod
    def _nested(cls, d: dict) -> dict:
        d["arms"] = {a: ArmSetup.from_dict(v) for a, v in (d.get("arms") or {}).items()}
        if isinstance(d.get("bound"), dict):
            d["bound"] = Bound.from_dict(d["bound"])
        if isinstance(d.get("diagonal_bound"), dict):
            d["diagonal_bound"] = DiagonalBound.from_dict(d["diagonal_bound"])
        return d


@dataclass(frozen=True, kw_only=True)
class RigidPrediction(Prediction):
    """Theorem 1 (one arm, eq. 28) or 2 (two arms, eq. 37) with the loop's extra delay e and, for
    two arms, the peer's wrench p samples later (controllers/peer_delay.py)."""

    model: ClassVar[str] = "rigid"
    rigid_theory: ClassVar[bool] = True
    Phi_eigenvalues: list | None = None       # eig(Phi_cl), Theorem 1: [[re, im], ...]
    A11_eigenvalues: list | None = None       # eig(A_11), Theorem 2
    peer_delay: int = 0
    loop_gain_eigenvalues: list = field(default_factory=list)   # eig(G), G = I - Phi_cl or I - A_11
    spectral_radius_e0: float | None = None   # max |1 - g| (e = 0)
    kappa_bound_e0: float | None = None


@dataclass(frozen=True, kw_only=True)
class CompliantPrediction(Prediction):
    """The single arm on the compliant surface: the sampled linearisation with the plant's own
    sub-steps and sensor timing (controllers.stability.contact_loop_matrix)."""

    model: ClassVar[str] = "compliant-linearised"
    rigid_theory: ClassVar[bool] = False
    contact: dict                    # {"stiffness": N/m, "damping": N s/m}
    substeps: int
    eigenvalues: list                # the six largest in modulus, [[re, im], ...]
    kappa_bound_rigid: float


@dataclass(frozen=True, kw_only=True)
class NumericalPrediction(Prediction):
    """The exact linearisation of one macro step of the simulated loop (cosim.theory.linearise),
    the bound by bisection of its spectral radius."""

    model: ClassVar[str] = "numerical"
    rigid_theory: ClassVar[bool] = False
    why_numerical: str
    plant: dict                      # the plant values the model depends on most
    eigenvalues: list
    fd_step: float
    fd_agreement: float
    states: int
    kappa_bound_rigid: float
    bound_fd_agreement: float | None = None


@dataclass(frozen=True)
class Unavailable(_Record):
    """No prediction: why (and, where only the exact linearisation would do, which model)."""

    available: ClassVar[bool] = False
    stable: ClassVar[None] = None
    spectral_radius: ClassVar[None] = None
    kappa_bound: ClassVar[None] = None
    diagonal_bound: ClassVar[None] = None
    bound: ClassVar[None] = None
    theorem: ClassVar[None] = None
    reason: str
    model: str | None = None
    why_numerical: str | None = None

    def as_dict(self) -> dict:
        return {"available": False, **super().as_dict()}


_MODELS = {c.model: c for c in (RigidPrediction, CompliantPrediction, NumericalPrediction)}


def from_dict(d) -> Prediction | Unavailable:
    """The record of a prediction's JSON (a log's `theory` metadata, ``rifi theory --json``)."""
    if not isinstance(d, dict) or not d.get("available"):
        d = d if isinstance(d, dict) else {}
        return Unavailable(reason=str(d.get("reason", "not recorded")), model=d.get("model"),
                           why_numerical=d.get("why_numerical"))
    return _MODELS.get(d.get("model", "rigid"), RigidPrediction).from_dict(d)


@dataclass(frozen=True)
class Segment(_Record):
    """The prediction for the stretch [t0, t1) s of a run, after the parameters in ``changed``."""

    t0: float
    t1: float
    changed: list
    prediction: Prediction | Unavailable

    @classmethod
    def _nested(cls, d: dict) -> dict:
        return {"t0": float(d.get("t0", 0.0)), "t1": float(d.get("t1", 0.0)),
                "changed": list(d.get("changed", [])), "prediction": from_dict(d.get("prediction"))}


@dataclass(frozen=True)
class ExactBound(_Record):
    """The kappa where the exact linearisation's spectral radius crosses 1 (None: not in the
    bracket), its bracket, the finite-difference step and two-step agreement, the radii at the
    bracket's ends and the number of linearisations made."""

    bound: float | None
    bracket: list
    fd_step: float
    fd_agreement: float
    radius_lo: float
    radius_hi: float
    probes: int

    def as_dict(self) -> dict:       # "bound": None is a result here, not an unset field
        return {f.name: plain(getattr(self, f.name)) for f in fields(self)}


@dataclass(frozen=True)
class ContactBound(_Record):
    """The linearised contact loop's least kappa (or scale along a ray) at stiffness k and
    damping c: ``bound`` with the plant's own sub-steps and sensor timing (None: no value
    stabilises the loop), ``bound_zoh`` with the plant discretised exactly and the sensor read
    at t_k, ``exact`` the exact linearisation's (kappa form, up to EXACT_MAX_STIFFNESS)."""

    bound: float | None
    bound_zoh: float | None
    substeps: int
    exact: ExactBound | None
    stiffness: float
    damping: float
    note: str

    def as_dict(self) -> dict:
        return {f.name: plain(getattr(self, f.name)) for f in fields(self)}


@dataclass(frozen=True)
class ConfigurationBound(_Record):
    """Theorem 1's bounds of the single arm at another configuration or tool: the pose (deg),
    whether it is within the joint limits, the Jacobian's condition number and least singular
    value, kappa* and the diagonal bound (m1, m2) with its scale."""

    q0_deg: list
    in_limits: bool
    cond_J: float
    sigma_min: float
    kappa_bound: float
    diagonal_bound: list
    scale: float
