"""[control] The controller contract: a controller is a composition of parts with a small, fixed interface.

A controller (:class:`Controller`) is five parts run in this order at every
control instant (every ``control_every`` RK4 steps, torque held in between):

1. **prefilter(s)** (:class:`Prefilter`, one or a tuple run in order) -- shapes the
   reference: reads ``bus.ref`` (the trajectory's angle, rate, acceleration at the
   instant), writes ``bus.r``; between two prefilters the loop copies ``bus.r`` into
   ``bus.ref``, so each one shapes the previous one's output;
2. **estimator(s)** (:class:`Estimator`, a tuple, run in order) -- read the
   measurements ``bus.theta_m, bus.dtheta_m, bus.q_m, bus.dq_m`` and the virtual
   control applied in the previous period ``bus.u_prev``; write the joint
   estimates ``bus.xhat`` (angle, rate, total disturbance) and/or the deflection
   rates ``bus.dq_hat``.  Before they run the loop sets the defaults
   ``xhat = [theta_m, dtheta_m, 0]`` and ``dq_hat = dq_m`` (measured values);
3. the loop evaluates the **design model** ``bus.M = M(theta_m, 0)``,
   ``bus.H = H(theta_m, xhat[:, 1], 0, 0)`` (the ",s" quantities of Eqs. 5-8) if
   any part has ``needs_design_model = True``;
4. **slow law** (:class:`SlowLaw`) -- writes ``bus.v`` from ``bus.r``, ``bus.xhat``
   (and ``bus.M``, ``bus.H``): a virtual control (acceleration) when a
   decoupling follows, a torque otherwise;
5. **decoupling** (:class:`Decoupling`) -- ``bus.tau_s`` from ``bus.v`` (``M_thetatheta,s v``
   or ``v``); its *inverse* maps a torque correction back to the virtual
   control (used for the ESO's input when the actuators limit the torque);
6. the loop limits ``tau_s`` to the actuators' reach when they are limited and the
   controller is limit-aware (``eso_input="applied"``, :mod:`flexarm.simulation.actuation`);
7. **fast law** (:class:`FastLaw`) -- writes ``bus.tau_f`` from ``bus.q_m``,
   ``bus.dq_hat``, ``bus.tau_s``, ``bus.M``, ``bus.H``, ``bus.theta_m``;
8. the loop applies ``tau = tau_s + tau_f`` through the actuator model into
   ``bus.tau`` and sets ``bus.u_prev = v`` (plus the inverse-decoupled torque
   shortfall when limit-aware).

A part is a frozen, keyword-only, validated dataclass (its configuration) that

* builds its arrays for a run, :meth:`Part.arrays` ``(ctx) -> {name: array}``
  (float64 or int64, C-contiguous), given a :class:`RunContext` (design arm,
  control period, sizes, initial measurement); they are built once per run;
* names its compiled step :attr:`Part.compiled_step` (a ``numba.njit`` function)
  and its plain-Python step :attr:`Part.python_step` (the reference), both
  called as ``step(k, t, bus, *arrays) -> bool`` with the arrays in the order of
  the dict; the step updates its arrays in place and writes its outputs into
  the bus; ``False`` stops the run (:attr:`Part.failure` says why);
* lists the arrays it carries from one instant to the next
  (:attr:`Part.state_arrays`, for the linearisation) and the ones the loop records
  at every saved instant (:attr:`Part.signals`, ``{signal name: array name}``).

The compiled loop is generated for each composition (the parts' compiled steps
called directly) and cached on disk by numba (:mod:`flexarm.simulation._loopgen`);
a part without a compiled step runs the whole controller through the plain-Python
reference loop (:mod:`flexarm.simulation._reference`), with a
:class:`SlowPathWarning`.  ``docs/controllers.md`` documents the contract and how
to write a part; ``examples/07_custom_part.py`` is a worked example.
"""

from __future__ import annotations

import dataclasses
from collections import namedtuple
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from .._validation import choice

__all__ = ["Bus", "BUS_FIELDS", "RunContext", "Part", "Prefilter", "Estimator", "SlowLaw", "Decoupling", "FastLaw",
           "NoPrefilter", "NoDecoupling", "NoFastLaw", "Controller", "SlowPathWarning", "ROLES"]

#: Fields of the signal bus, in order, with their shapes (``n`` joints, ``nq`` design-model modal coordinates,
#: ``Nd = n + nq``).  Every field is a float64 C-contiguous array owned by the loop.
BUS_FIELDS = (
    ("ref", "(n, 3)", "reference of the trajectory at the instant: angle, rate, acceleration (rad, rad/s, rad/s^2)"),
    ("r", "(n, 3)", "shaped reference (prefilter output), same columns"),
    ("theta_m", "(n,)", "measured joint angles (sensor model applied: quantised, noisy, delayed)"),
    ("dtheta_m", "(n,)", "measured joint rates (delayed)"),
    ("q_m", "(nq,)", "measured design-model modal coordinates (strain gauges, least-squares fit, noisy, delayed)"),
    ("dq_m", "(nq,)", "their true rates (delayed): what rate_source='true' feeds back"),
    ("xhat", "(n, 3)", "joint estimates: angle, rate, total disturbance f (Eq. 9); default measured, measured, 0"),
    ("dq_hat", "(nq,)", "deflection-rate estimate; default dq_m"),
    ("M", "(Nd, Nd)", "design-model mass matrix at (theta_m, q = 0), if a part needs the design model"),
    ("H", "(Nd,)", "design-model bias forces at (theta_m, xhat[:, 1], q = 0, dq = 0), same condition"),
    ("v", "(n,)", "slow-law output: virtual control (with a decoupling) or torque"),
    ("tau_s", "(n,)", "slow torque (N m)"),
    ("tau_f", "(n,)", "fast torque (N m)"),
    ("tau", "(n,)", "torque applied to the plant (N m): over the previous period on entry, the new one on exit"),
    ("u_prev", "(n,)", "virtual control applied over the previous period (the ESO's input)"),
)

#: The signal bus every step receives (a namedtuple of arrays; numba compiles attribute access to a field load).
Bus = namedtuple("Bus", [f[0] for f in BUS_FIELDS])

ROLES = ("prefilter", "estimator", "slow_law", "decoupling", "fast_law")


class SlowPathWarning(UserWarning):
    """A controller part has no compiled step: the run uses the plain-Python reference loop (slow)."""


@dataclass(frozen=True)
class RunContext:
    """What a part may know when it builds its arrays for a run.

    Attributes
    ----------
    design_arm : FlexibleArm
        The controller's design model.
    control_period : float
        ``Tc = control_every * dt`` (s).
    dt : float
        RK4 step (s).
    n_joints, n_modes : int
        ``n`` and ``nq`` (modal coordinates of the design model).
    theta0 : numpy.ndarray
        True initial joint angles (n,) (the observers start there).
    q0 : numpy.ndarray
        Initial design-model modal coordinates (nq,), ``C_q q_plant(0)``.
    reference0 : numpy.ndarray
        Reference at ``t = 0`` (n, 3): angle, rate, acceleration.
    reference : numpy.ndarray or None
        The reference at every control instant of the run, ``(instants, n, 3)`` (read-only; ``None`` when
        the loop is not driven by a known trajectory).  A part may design itself from it (e.g. an input
        shaper designed at the final configuration); its step must still be causal.
    """

    design_arm: object
    control_period: float
    dt: float
    n_joints: int
    n_modes: int
    theta0: np.ndarray
    q0: np.ndarray
    reference0: np.ndarray
    reference: np.ndarray | None = None


class Part:
    """Base of every controller part (subclass one of the role classes, as a frozen dataclass).

    Class attributes a part sets:

    ``compiled_step``
        ``numba.njit`` function ``step(k, t, bus, *arrays) -> bool`` (``None``: no
        compiled step, the run takes the slow path).  Store it with
        ``staticmethod(...)``.
    ``python_step``
        Plain-Python function with the same signature and semantics (the reference).
    ``needs_design_model``
        Whether the step reads ``bus.M`` / ``bus.H``.
    ``state_arrays``
        Names of the arrays carried from one control instant to the next.
    ``signals``
        ``{signal name: array name}`` recorded at every saved instant
        (``SimulationResult.signals``).
    ``failure``
        What a ``False`` return means (in the divergence message).
    """

    role: ClassVar[str] = ""
    compiled_step: ClassVar = None
    python_step: ClassVar = None
    needs_design_model: ClassVar[bool] = False
    state_arrays: ClassVar[tuple] = ()
    signals: ClassVar[dict] = {}
    failure: ClassVar[str] = "the part reported a failure"

    def arrays(self, ctx: RunContext) -> dict:
        """The part's arrays for a run, ``{name: array}`` (float64 or int64; order = step arguments)."""
        raise NotImplementedError(f"{type(self).__name__} must define arrays(ctx)")

    @property
    def label(self) -> str:
        return type(self).__name__

    @property
    def has_compiled_step(self) -> bool:
        return self.compiled_step is not None

    def describe(self) -> dict:
        """Plain-data configuration (the dataclass fields)."""
        out = {"part": self.label}
        if dataclasses.is_dataclass(self):
            for f in dataclasses.fields(self):
                v = getattr(self, f.name)
                out[f.name] = v.tolist() if isinstance(v, np.ndarray) else v
        return out

    def check(self, design_arm) -> None:
        """Validate the part against the design model (sizes); raise ValueError naming the field."""


class Prefilter(Part):
    """Reference prefilter: reads ``bus.ref``, writes ``bus.r`` (TD, input shaper, none)."""

    role = "prefilter"


class Estimator(Part):
    """Estimator: writes ``bus.xhat`` and/or ``bus.dq_hat`` from the measurements (ESO, deflection-rate TD)."""

    role = "estimator"


class SlowLaw(Part):
    """Slow law: writes ``bus.v`` (virtual control, or torque without decoupling)."""

    role = "slow_law"


class Decoupling(Part):
    """Decoupling: ``bus.tau_s`` from ``bus.v``; ``inverse`` maps a torque correction ``dtau`` in place to ``v`` units.

    ``compiled_inverse`` / ``python_inverse``: ``inverse(k, t, bus, dtau, *arrays) -> bool``.
    """

    role = "decoupling"
    compiled_inverse: ClassVar = None
    python_inverse: ClassVar = None


class FastLaw(Part):
    """Fast law: writes ``bus.tau_f`` (LQR + boundary-layer correction, deflection-rate feedback, none)."""

    role = "fast_law"


# --------------------------------------------------------------------------------------------- "none" parts
def _copy_reference_py(k, t, bus):
    bus.r[:] = bus.ref
    return True


def _noop_py(k, t, bus, *arrays):
    return True


def _pass_through_py(k, t, bus):
    bus.tau_s[:] = bus.v
    return True


def _zero_fast_py(k, t, bus):
    bus.tau_f[:] = 0.0
    return True


def _compiled_none_steps():
    from . import _kernels as ck

    return ck.copy_reference_step_k, ck.noop_inverse_k, ck.pass_through_step_k, ck.zero_fast_step_k


@dataclass(frozen=True, kw_only=True)
class NoPrefilter(Prefilter):
    """No prefilter: ``r = ref`` (the raw trajectory, with its analytic rate and acceleration)."""

    python_step = staticmethod(_copy_reference_py)

    def arrays(self, ctx):
        return {}


@dataclass(frozen=True, kw_only=True)
class NoDecoupling(Decoupling):
    """No decoupling: ``tau_s = v`` (the slow law outputs a torque); the inverse is the identity."""

    python_step = staticmethod(_pass_through_py)
    python_inverse = staticmethod(_noop_py)

    def arrays(self, ctx):
        return {}


@dataclass(frozen=True, kw_only=True)
class NoFastLaw(FastLaw):
    """No fast law: ``tau_f = 0``."""

    python_step = staticmethod(_zero_fast_py)

    def arrays(self, ctx):
        return {}


def _attach_none_kernels():
    """The compiled steps of the "none" parts (kept in :mod:`flexarm.control._kernels`)."""
    cp, noop, passthru, zero = _compiled_none_steps()
    NoPrefilter.compiled_step = staticmethod(cp)
    NoDecoupling.compiled_step = staticmethod(passthru)
    NoDecoupling.compiled_inverse = staticmethod(noop)
    NoFastLaw.compiled_step = staticmethod(zero)


_attach_none_kernels()


# --------------------------------------------------------------------------------------------- composition
@dataclass(frozen=True, kw_only=True, eq=False)
class Controller:
    """A controller on the contract: prefilter -> estimator(s) -> slow law -> decoupling -> fast law.

    Attributes
    ----------
    name : str
        Label in results and reports.
    design_arm : FlexibleArm
        The model the parts are designed on (and the loop's design-model evaluation).
    prefilter : Prefilter or tuple of Prefilter
        Default :class:`NoPrefilter`.  Several prefilters run in order, each on the
        previous one's output: between two of them the loop copies ``bus.r`` into
        ``bus.ref`` (e.g. an input shaper in front of the ADRC's tracking
        differentiators, :mod:`flexarm.control.input_shaping`).  A tuple of one part
        is stored as that part, an empty one as :class:`NoPrefilter`.
    estimator : Estimator or tuple of Estimator
        Run in order; default none (measured angles and rates, true deflection rates).
    slow_law : SlowLaw
    decoupling : Decoupling
        Default :class:`NoDecoupling`.
    fast_law : FastLaw
        Default :class:`NoFastLaw`.
    eso_input : {"applied", "commanded"}
        With limited actuators: ``"applied"`` makes the controller limit-aware (the slow
        torque is limited before the fast law uses it and ``bus.u_prev`` is the virtual
        control actually applied); ``"commanded"`` feeds back the commanded one.
    """

    name: str = "custom"
    design_arm: object
    prefilter: Prefilter = NoPrefilter()
    estimator: tuple = ()
    slow_law: SlowLaw
    decoupling: Decoupling = NoDecoupling()
    fast_law: FastLaw = NoFastLaw()
    eso_input: str = "applied"

    def __post_init__(self):
        from ..model.arm import FlexibleArm

        if not isinstance(self.name, str) or not self.name:
            raise TypeError(f"name must be a non-empty string, got {self.name!r}")
        if not isinstance(self.design_arm, FlexibleArm):
            raise TypeError(f"design_arm must be a flexarm.FlexibleArm, got {type(self.design_arm).__name__}")
        est = self.estimator
        if isinstance(est, Part):
            est = (est,)
        elif est is None:
            est = ()
        if not isinstance(est, (tuple, list)):
            raise TypeError(f"estimator must be an Estimator or a tuple of them, got {type(est).__name__}")
        object.__setattr__(self, "estimator", tuple(est))
        pre = self.prefilter
        if isinstance(pre, (tuple, list)):
            for i, p in enumerate(pre):
                if not isinstance(p, Prefilter):
                    raise TypeError(f"prefilter[{i}] must be a flexarm.controllers.Prefilter, got {type(p).__name__}")
            pre = NoPrefilter() if not pre else (pre[0] if len(pre) == 1 else tuple(pre))
            object.__setattr__(self, "prefilter", pre)
        for role, cls in (("slow_law", SlowLaw), ("decoupling", Decoupling), ("fast_law", FastLaw)) + (
                (("prefilter", Prefilter),) if not isinstance(self.prefilter, tuple) else ()):
            part = getattr(self, role)
            if not isinstance(part, cls):
                raise TypeError(f"{role} must be a flexarm.controllers.{cls.__name__}, got {type(part).__name__}")
        for i, e in enumerate(self.estimator):
            if not isinstance(e, Estimator):
                raise TypeError(f"estimator[{i}] must be a flexarm.controllers.Estimator, got {type(e).__name__}")
        choice("eso_input", self.eso_input, ("applied", "commanded"))
        for role, part in self.parts:
            if part.python_step is None and part.compiled_step is None:
                raise TypeError(f"{role} part {part.label} defines neither compiled_step nor python_step")
            part.check(self.design_arm)

    @property
    def prefilters(self) -> tuple:
        """The prefilter(s) as a tuple, in execution order."""
        return self.prefilter if isinstance(self.prefilter, tuple) else (self.prefilter,)

    @property
    def parts(self) -> tuple:
        """``(role, part)`` in execution order (prefilters and estimators one entry each)."""
        return (*(("prefilter", p) for p in self.prefilters), *(("estimator", e) for e in self.estimator),
                ("slow_law", self.slow_law), ("decoupling", self.decoupling), ("fast_law", self.fast_law))

    @property
    def n_joints(self) -> int:
        return self.design_arm.n_joints

    @property
    def compiled(self) -> bool:
        """Whether every part has a compiled step (else :func:`flexarm.simulate` takes the slow path)."""
        ok = all(p.has_compiled_step for _, p in self.parts)
        return ok and self.decoupling.compiled_inverse is not None

    @property
    def needs_design_model(self) -> bool:
        return any(p.needs_design_model for _, p in self.parts)

    @property
    def uses_adrc(self) -> bool:
        """Whether an estimator is an extended state observer (results then carry ``eso``)."""
        return any(getattr(e, "is_eso", False) for e in self.estimator)

    def describe(self) -> dict:
        """Plain-data summary: name, eso_input and each part's configuration."""
        pre = self.prefilters
        parts = ({"prefilter": pre[0].describe()} if len(pre) == 1 else
                 {f"prefilter[{i}]": p.describe() for i, p in enumerate(pre)})
        parts.update({f"estimator[{i}]": e.describe() for i, e in enumerate(self.estimator)})
        parts.update({role: getattr(self, role).describe() for role in ("slow_law", "decoupling", "fast_law")})
        return {"name": self.name, "eso_input": self.eso_input, "parts": parts}
