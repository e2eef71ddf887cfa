"""[simulation] Container for simulation output, with export to xarray / pandas / disk.

:class:`SimulationResult` only *holds* labelled data; simulation and metric
computations live elsewhere (:mod:`flexarm.simulation.metrics`, the simulator).

Array shapes (``T`` samples, ``n`` joints/links, ``nq`` modal coordinates,
``k`` extended-state-observer states per joint):

=================  ============  =====================================
name               shape         meaning (units)
=================  ============  =====================================
``t``              (T,)          time (s), strictly increasing
``theta``          (T, n)        joint angles (rad)
``dtheta``         (T, n)        joint rates (rad/s)
``q``              (T, nq)       modal coordinates (m, see below)
``dq``             (T, nq)       modal rates (m/s)
``theta_d``        (T, n)        raw desired angles (rad)
``theta_d_hat``    (T, n)        TD estimate of theta_d (rad)
``dtheta_d_hat``   (T, n)        TD estimate of its rate (rad/s)
``ddtheta_d_hat``  (T, n)        TD estimate of its acceleration (rad/s^2)
``eso``            (T, n, k)     ESO states; state ``x_j`` in rad/s^(j-1)
``tau_s``          (T, n)        slow (rigid) control torque (N m)
``tau_f``          (T, n)        fast (vibration) control torque (N m)
``tau_applied``    (T, n)        torque applied to the plant (N m): ``tau_s + tau_f``
                                 unless the actuators limit it
``theta_measured`` (T, n)        joint angles as the controller received them
                                 (quantised, noisy, delayed; rad)
``q_measured``     (T, nqd)      design-model modal coordinates as the controller
                                 received them (m)
``tip_deflection`` (T, n)        tip deflection of each link (m)
``end_effector``   (T, 2)        end-effector position x, y (m)
``signals``        {name: (T,..)} signals recorded by the controller's parts
                                 (:attr:`flexarm.controllers.Part.signals`,
                                 e.g. a part's state; ``eso`` goes to ``eso``)
=================  ============  =====================================

Modal coordinates are reported in m, which holds for dimensionless assumed
mode shapes; other normalisations change their units (the ``units``
attribute is descriptive only).

NetCDF files are written with ``engine="scipy"`` (NetCDF-3, no netCDF4
dependency) and read back with :func:`load_result`.  Because NetCDF-3
cannot store zero-length dimensions, variables with an empty dimension
(e.g. ``eso`` when ``k = 0``) are omitted from the file and rebuilt on load.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping, Sequence
from numbers import Integral, Real
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from flexarm.simulation import metrics as _metrics
from flexarm.control.trajectories import Trajectory, trajectory_from_dict

if TYPE_CHECKING:  # pragma: no cover
    import pandas as pd
    import xarray as xr
    from matplotlib.figure import Figure

__all__ = ["SimulationResult", "load_result", "VARIABLES"]

FloatArray = NDArray[np.float64]

#: name -> (dims, units, long_name) of every data variable.
VARIABLES: dict[str, tuple[tuple[str, ...], str, str]] = {
    "theta": (("time", "joint"), "rad", "joint angle"),
    "dtheta": (("time", "joint"), "rad/s", "joint angular velocity"),
    "q": (("time", "mode"), "m", "modal coordinate (assumed-mode amplitude)"),
    "dq": (("time", "mode"), "m/s", "modal coordinate rate"),
    "theta_d": (("time", "joint"), "rad", "desired joint angle (raw reference)"),
    "theta_d_hat": (("time", "joint"), "rad", "tracking-differentiator estimate of desired angle"),
    "dtheta_d_hat": (
        ("time", "joint"),
        "rad/s",
        "tracking-differentiator estimate of desired angular velocity",
    ),
    "ddtheta_d_hat": (
        ("time", "joint"),
        "rad/s^2",
        "tracking-differentiator estimate of desired angular acceleration",
    ),
    "eso": (
        ("time", "joint", "eso_state"),
        "rad s^-(j-1) for state xj",
        "extended state observer states (x1 angle, x2 rate, x3 total disturbance, ...)",
    ),
    "tau_s": (("time", "joint"), "N m", "slow-subsystem control torque"),
    "tau_f": (("time", "joint"), "N m", "fast-subsystem control torque"),
    "tau_applied": (("time", "joint"), "N m", "joint torque applied to the plant (after actuator limits)"),
    "theta_measured": (("time", "joint"), "rad", "joint angle as measured by the controller (sensor model)"),
    "q_measured": (("time", "design_mode"), "m", "design-model modal coordinate as measured by the controller"),
    "tip_deflection": (("time", "joint"), "m", "tip deflection of link"),
    "end_effector": (("time", "axis"), "m", "end-effector position"),
}

# Dataset attributes written by SimulationResult itself.
_RESERVED_ATTRS = frozenset(
    {"controller", "dt", "control_period", "trajectory", "flexarm_version", "n_eso_states"}
)


def _eso_units(k: int) -> list[str]:
    units = []
    for j in range(1, k + 1):
        p = j - 1
        units.append("rad" if p == 0 else ("rad/s" if p == 1 else f"rad/s^{p}"))
    return units


def _default_mode_labels(n: int, nq: int) -> list[str]:
    """``q11, q12, q21, ...`` (link, mode) when ``nq`` is a multiple of ``n``."""
    if nq == 0:
        return []
    if nq % n == 0:
        m = nq // n
        sep = "" if m < 10 else "_"  # same convention as FlexibleArm.coordinate_labels
        return [f"q{i}{sep}{j}" for i in range(1, n + 1) for j in range(1, m + 1)]
    return [f"q{j}" for j in range(1, nq + 1)]


def _describe(value) -> str:
    from .._validation import describe

    return describe(value)


def _read_only(a: FloatArray) -> FloatArray:
    a.flags.writeable = False
    return a


class SimulationResult:
    """Labelled time histories of one closed-loop simulation.

    All arguments are keyword-only.  Arrays are copied to read-only float64
    arrays; NaNs are allowed in data (not in ``t``).

    Parameters
    ----------
    t : array_like, shape (T,)
        Sample times (s), finite and strictly increasing.
    theta, dtheta : array_like, shape (T, n)
        Joint angles (rad) and rates (rad/s).
    q, dq : array_like, shape (T, nq)
        Modal coordinates and rates.
    theta_d : array_like, shape (T, n)
        Raw desired joint angles (rad).
    theta_d_hat, dtheta_d_hat, ddtheta_d_hat : array_like, shape (T, n), optional
        Tracking-differentiator estimates; NaN-filled if omitted (controllers
        without a TD).
    eso : array_like, shape (T, n, k), optional
        Extended-state-observer states; ``k = 0`` if omitted.
    tau_s : array_like, shape (T, n)
        Slow control torque (N m).
    tau_f : array_like, shape (T, n), optional
        Fast control torque (N m); zeros if omitted.
    tau_applied : array_like, shape (T, n), optional
        Torque applied to the plant (N m); ``tau_s + tau_f`` if omitted.
    theta_measured : array_like, shape (T, n), optional
        Joint angles the controller received (rad); ``theta`` if omitted.
    q_measured : array_like, shape (T, nqd), optional
        Design-model modal coordinates the controller received (m); ``q`` if omitted.
    design_mode_labels : sequence of str, optional
        ``nqd`` labels of the columns of ``q_measured``; ``mode_labels`` if omitted.
    tip_deflection : array_like, shape (T, n)
        Tip deflection of each link (m).
    end_effector : array_like, shape (T, 2)
        End-effector position (m).
    controller : str
        Controller name, e.g. ``"ADRC-NPD"``.
    trajectory : flexarm.trajectories.Trajectory
        Reference trajectory (supplies ``initial``, ``final``, ``end_time``);
        must have ``n`` joints.
    dt : float
        Integration step (s), > 0.
    control_period : float
        Controller sampling period (s), > 0.
    mode_labels : sequence of str, optional
        ``nq`` unique labels of the modal coordinates; default
        ``"q11", "q12", "q21", ...`` (link, mode) when ``nq`` is a multiple
        of ``n``, else ``"q1", "q2", ...``.  Pass the modal part of
        ``FlexibleArm.coordinate_labels`` for arms with unequal mode counts.
    attrs : mapping of str to (float, int or str), optional
        Free metadata (e.g. payload mass).  Keys must not clash with
        ``controller``, ``dt``, ``control_period``, ``trajectory``,
        ``flexarm_version``, ``n_eso_states``.

    Raises
    ------
    ValueError
        If an argument has the wrong shape, type or value; the message names
        the argument.
    """

    def __init__(
        self,
        *,
        t: ArrayLike,
        theta: ArrayLike,
        dtheta: ArrayLike,
        q: ArrayLike,
        dq: ArrayLike,
        theta_d: ArrayLike,
        tau_s: ArrayLike,
        tip_deflection: ArrayLike,
        end_effector: ArrayLike,
        controller: str,
        trajectory: Trajectory,
        dt: float,
        control_period: float,
        theta_d_hat: ArrayLike | None = None,
        dtheta_d_hat: ArrayLike | None = None,
        ddtheta_d_hat: ArrayLike | None = None,
        eso: ArrayLike | None = None,
        tau_f: ArrayLike | None = None,
        tau_applied: ArrayLike | None = None,
        theta_measured: ArrayLike | None = None,
        q_measured: ArrayLike | None = None,
        design_mode_labels: Sequence[str] | None = None,
        mode_labels: Sequence[str] | None = None,
        attrs: Mapping[str, Any] | None = None,
        signals: Mapping[str, ArrayLike] | None = None,
    ) -> None:
        tt = self._array("t", t)
        if tt.ndim != 1 or tt.size == 0:
            raise ValueError(f"t must be a non-empty 1-D array; got shape {tt.shape}")
        if not np.all(np.isfinite(tt)):
            raise ValueError("t must contain only finite times")
        if np.any(np.diff(tt) <= 0.0):
            raise ValueError("t must be strictly increasing")
        T = tt.size

        th = self._array("theta", theta)
        if th.ndim != 2 or th.shape[0] != T or th.shape[1] < 1:
            raise ValueError(
                f"theta must have shape (T, n) = ({T}, n) with n >= 1; got {th.shape}"
            )
        n = th.shape[1]

        def joint_array(name: str, value: ArrayLike | None, fill: float | None) -> FloatArray:
            if value is None:
                if fill is None:
                    raise ValueError(f"{name} is required")
                return np.full((T, n), fill)
            arr = self._array(name, value)
            if arr.shape != (T, n):
                raise ValueError(f"{name} must have shape ({T}, {n}); got {arr.shape}")
            return arr

        q_arr = self._array("q", q)
        if q_arr.ndim != 2 or q_arr.shape[0] != T:
            raise ValueError(f"q must have shape ({T}, nq); got {q_arr.shape}")
        nq = q_arr.shape[1]
        dq_arr = self._array("dq", dq)
        if dq_arr.shape != (T, nq):
            raise ValueError(f"dq must have shape ({T}, {nq}) like q; got {dq_arr.shape}")

        if eso is None:
            eso_arr = np.zeros((T, n, 0))
        else:
            eso_arr = self._array("eso", eso)
            if eso_arr.ndim != 3 or eso_arr.shape[:2] != (T, n):
                raise ValueError(f"eso must have shape ({T}, {n}, k); got {eso_arr.shape}")

        ee = self._array("end_effector", end_effector)
        if ee.shape != (T, 2):
            raise ValueError(f"end_effector must have shape ({T}, 2); got {ee.shape}")

        if not isinstance(controller, str) or not controller:
            raise ValueError(f"controller must be a non-empty str; got {controller!r}")
        if not isinstance(trajectory, Trajectory):
            raise ValueError(
                "trajectory must be a flexarm.trajectories.Trajectory "
                f"(Maneuver, Step or Sampled); got {type(trajectory).__name__}"
            )
        if trajectory.n_joints != n:
            raise ValueError(
                f"trajectory must have n = {n} joints like theta; "
                f"got {trajectory.n_joints}"
            )
        dt_f = self._positive("dt", dt)
        cp_f = self._positive("control_period", control_period)

        if mode_labels is None:
            labels = _default_mode_labels(n, nq)
        else:
            if isinstance(mode_labels, str):
                raise ValueError("mode_labels must be a sequence of str, not a single str")
            labels = list(mode_labels)
            if len(labels) != nq or not all(isinstance(s, str) and s for s in labels):
                raise ValueError(
                    f"mode_labels must be {nq} non-empty strings (one per column of q); "
                    f"got {labels!r}"
                )
            if len(set(labels)) != nq:
                raise ValueError(f"mode_labels must be unique; got {labels!r}")

        self.t = _read_only(tt)
        self.theta = _read_only(th)
        self.dtheta = _read_only(joint_array("dtheta", dtheta, None))
        self.q = _read_only(q_arr)
        self.dq = _read_only(dq_arr)
        self.theta_d = _read_only(joint_array("theta_d", theta_d, None))
        self.theta_d_hat = _read_only(joint_array("theta_d_hat", theta_d_hat, np.nan))
        self.dtheta_d_hat = _read_only(joint_array("dtheta_d_hat", dtheta_d_hat, np.nan))
        self.ddtheta_d_hat = _read_only(joint_array("ddtheta_d_hat", ddtheta_d_hat, np.nan))
        self.eso = _read_only(eso_arr)
        self.tau_s = _read_only(joint_array("tau_s", tau_s, None))
        self.tau_f = _read_only(joint_array("tau_f", tau_f, 0.0))
        if tau_applied is None:
            self.tau_applied = _read_only(self.tau_s + self.tau_f)
        else:
            self.tau_applied = _read_only(joint_array("tau_applied", tau_applied, None))
        if theta_measured is None:
            self.theta_measured = _read_only(self.theta.copy())
        else:
            self.theta_measured = _read_only(joint_array("theta_measured", theta_measured, None))
        if q_measured is None:
            qm = q_arr.copy()
            dlabels = list(labels)
        else:
            qm = self._array("q_measured", q_measured)
            if qm.ndim != 2 or qm.shape[0] != T:
                raise ValueError(f"q_measured must have shape ({T}, nqd); got {qm.shape}")
            if design_mode_labels is None:
                dlabels = _default_mode_labels(n, qm.shape[1])
            else:
                dlabels = [str(v) for v in design_mode_labels]
                if len(dlabels) != qm.shape[1] or len(set(dlabels)) != len(dlabels):
                    raise ValueError(f"design_mode_labels must be {qm.shape[1]} unique strings (one per column of "
                                     f"q_measured); got {design_mode_labels!r}")
        self.q_measured = _read_only(qm)
        self.design_mode_labels = dlabels
        self.tip_deflection = _read_only(joint_array("tip_deflection", tip_deflection, None))
        self.end_effector = _read_only(ee)
        self.controller = controller
        self.trajectory = trajectory
        self.dt = dt_f
        self.control_period = cp_f
        self.mode_labels = labels
        self.attrs = self._check_attrs(attrs)
        self.signals = {}
        if signals is not None:
            if not isinstance(signals, Mapping):
                raise ValueError(f"signals must be a dict {{name: array}}; got {type(signals).__name__}")
            for key, val in signals.items():
                if not isinstance(key, str) or not key.isidentifier():
                    raise ValueError(f"signals keys must be identifiers; got {key!r}")
                arr = self._array(f"signals[{key!r}]", val)
                if arr.ndim < 1 or arr.shape[0] != T:
                    raise ValueError(f"signals[{key!r}] must have {T} rows (one per sample); got shape {arr.shape}")
                self.signals[key] = _read_only(arr)

    # ------------------------------------------------------------------
    # validation helpers
    # ------------------------------------------------------------------
    @staticmethod
    def _array(name: str, value: Any) -> FloatArray:
        try:
            return np.array(value, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{name} must be a numeric array; got {type(value).__name__}") from exc

    @staticmethod
    def _positive(name: str, value: Any) -> float:
        try:
            v = float(value)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{name} must be a finite number in (0, inf); got {value!r}") from exc
        if not (math.isfinite(v) and v > 0.0):
            raise ValueError(f"{name} must be a finite number in (0, inf); got {value!r}")
        return v

    @staticmethod
    def _check_attrs(attrs: Mapping[str, Any] | None) -> dict[str, float | int | str]:
        out: dict[str, float | int | str] = {}
        if attrs is None:
            return out
        if not isinstance(attrs, Mapping):
            raise ValueError(f"attrs must be a dict; got {type(attrs).__name__}")
        for key, val in attrs.items():
            if not isinstance(key, str) or not key:
                raise ValueError(f"attrs keys must be non-empty str; got {key!r}")
            if key in _RESERVED_ATTRS:
                raise ValueError(
                    f"attrs[{key!r}] clashes with a reserved attribute "
                    f"({sorted(_RESERVED_ATTRS)})"
                )
            if isinstance(val, (bool, np.bool_)):
                raise ValueError(
                    f"attrs[{key!r}] must be a float, int or str (store booleans as 0/1); "
                    f"got {val!r}"
                )
            if isinstance(val, str):
                out[key] = val
            elif isinstance(val, Integral):
                out[key] = int(val)
            elif isinstance(val, Real):
                out[key] = float(val)
            else:
                raise ValueError(
                    f"attrs[{key!r}] must be a float, int or str; got {type(val).__name__}"
                )
        return out

    # ------------------------------------------------------------------
    # basic properties
    # ------------------------------------------------------------------
    @property
    def n_samples(self) -> int:
        """Number of samples ``T``."""
        return int(self.t.size)

    @property
    def n_joints(self) -> int:
        """Number of joints/links ``n``."""
        return int(self.theta.shape[1])

    @property
    def n_modes(self) -> int:
        """Number of modal coordinates ``nq``."""
        return int(self.q.shape[1])

    @property
    def n_eso_states(self) -> int:
        """Number of ESO states per joint ``k``."""
        return int(self.eso.shape[2])

    @property
    def tau(self) -> FloatArray:
        """Joint torque applied to the plant, shape ``(T, n)``, N m (``tau_s + tau_f`` without actuator limits)."""
        return self.tau_applied

    def __repr__(self) -> str:
        return (
            f"SimulationResult(controller={self.controller!r}, n_joints={self.n_joints}, "
            f"n_modes={self.n_modes}, n_samples={self.n_samples}, "
            f"t=[{self.t[0]:g}, {self.t[-1]:g}] s, trajectory={type(self.trajectory).__name__})"
        )

    # ------------------------------------------------------------------
    # metrics
    # ------------------------------------------------------------------
    def metrics(self, band: float = 0.02) -> list[dict[str, Any]]:
        """Per-joint performance metrics (:func:`flexarm.simulation.metrics.joint_metrics`).

        Uses the raw desired trajectory ``theta_d`` for the RMS error, the
        trajectory's ``initial``/``final``/``end_time`` and the applied torque
        ``tau_applied``.

        Parameters
        ----------
        band : float, default 0.02
            Settling band as a fraction of the amplitude.

        Returns
        -------
        list of dict
            One dict per joint; see :func:`flexarm.simulation.metrics.joint_metrics`.
        """
        traj = self.trajectory
        return _metrics.joint_metrics(
            self.t,
            self.theta,
            self.theta_d,
            traj.initial,
            traj.final,
            traj.end_time,
            self.tip_deflection,
            self.tau,
            band=band,
        )

    # ------------------------------------------------------------------
    # conversion
    # ------------------------------------------------------------------
    def to_xarray(self) -> "xr.Dataset":
        """Labelled :class:`xarray.Dataset`.

        Dimensions ``time`` (s), ``joint`` (1..n), ``mode`` (``mode_labels``),
        ``eso_state`` (``x1..xk``) and ``axis`` (``x``, ``y``).  Every
        variable carries ``units`` and ``long_name`` attributes; the
        ``eso_units`` coordinate gives the unit of each ESO state.  Dataset
        attributes hold ``controller``, ``dt``, ``control_period``,
        ``trajectory`` (JSON from :meth:`Trajectory.to_dict`),
        ``flexarm_version``, ``n_eso_states`` and the user ``attrs``.

        Returns
        -------
        xarray.Dataset
        """
        import xarray as xr

        from flexarm._version import __version__

        k = self.n_eso_states
        data_vars = {}
        for name, (dims, units, long_name) in VARIABLES.items():
            data_vars[name] = xr.Variable(
                dims, np.array(getattr(self, name)), {"units": units, "long_name": long_name}
            )
        coords = {
            "time": ("time", np.array(self.t), {"units": "s", "long_name": "time"}),
            "joint": ("joint", np.arange(1, self.n_joints + 1, dtype=np.int32),
                      {"units": "1", "long_name": "joint / link index (1-based)"}),
            "mode": ("mode", np.array(self.mode_labels, dtype=str),
                     {"units": "1", "long_name": "modal coordinate label (link, mode)"}),
            "design_mode": ("design_mode", np.array(self.design_mode_labels, dtype=str),
                            {"units": "1", "long_name": "modal coordinate of the controller's design model"}),
            "eso_state": ("eso_state", np.array([f"x{j}" for j in range(1, k + 1)], dtype=str),
                          {"units": "1", "long_name": "ESO state label"}),
            "eso_units": ("eso_state", np.array(_eso_units(k), dtype=str),
                          {"units": "1", "long_name": "units of each ESO state"}),
            "axis": ("axis", np.array(["x", "y"]), {"units": "1", "long_name": "Cartesian axis"}),
        }
        attrs: dict[str, Any] = {
            "controller": self.controller,
            "dt": self.dt,
            "control_period": self.control_period,
            "trajectory": json.dumps(self.trajectory.to_dict()),
            "flexarm_version": __version__,
            "n_eso_states": k,
        }
        attrs.update(self.attrs)
        for key, arr in self.signals.items():
            dims = ("time",) + tuple(f"signal_{key}_{d}" for d in range(1, arr.ndim))
            data_vars[f"signal_{key}"] = xr.Variable(dims, np.array(arr), {"units": "part-defined",
                                                                          "long_name": f"controller part signal {key}"})
        return xr.Dataset(data_vars=data_vars, coords=coords, attrs=attrs)

    @classmethod
    def from_xarray(cls, ds: "xr.Dataset") -> "SimulationResult":
        """Rebuild a result from :meth:`to_xarray` output (or a loaded file).

        Variables missing because of empty dimensions (``eso`` with
        ``k = 0``, ``q``/``dq`` with ``nq = 0``) are recreated empty.

        Parameters
        ----------
        ds : xarray.Dataset

        Returns
        -------
        SimulationResult
        """
        import xarray as xr

        if not isinstance(ds, xr.Dataset):
            raise TypeError(f"ds must be an xarray.Dataset (SimulationResult.to_xarray), got {type(ds).__name__}")
        for key in ("time", "joint"):
            if key not in ds.variables:
                raise ValueError(f"ds is not a flexarm result dataset (missing the coordinate {key!r})")
        t = np.asarray(ds["time"].values, dtype=np.float64)
        n = int(ds.sizes["joint"])
        T = t.size
        for key in ("controller", "dt", "control_period", "trajectory"):
            if key not in ds.attrs:
                raise ValueError(f"ds is not a flexarm result dataset (missing attribute {key!r})")

        def number(key, kind=float):
            try:
                return kind(ds.attrs[key])
            except (TypeError, ValueError, OverflowError):
                raise ValueError(f"attribute {key!r} = {_describe(ds.attrs[key])} is not "
                                 f"{'a number' if kind is float else 'an integer'}") from None

        labels = [str(s) for s in ds["mode"].values] if "mode" in ds.coords else []
        nq = len(labels)
        dlabels = [str(s) for s in ds["design_mode"].values] if "design_mode" in ds.coords else list(labels)
        k = number("n_eso_states", int) if "n_eso_states" in ds.attrs else int(ds.sizes.get("eso_state", 0))
        if k < 0 or ("eso" in ds.variables and k != int(ds.sizes.get("eso_state", -1))):
            raise ValueError(f"attribute 'n_eso_states' = {k} does not match the variable eso "
                             f"({int(ds.sizes.get('eso_state', 0))} states)")
        # variables always written (NetCDF-3 omits only those with an empty dimension)
        required = ["theta", "dtheta", "theta_d", "tau_s", "tip_deflection", "end_effector"]
        required += ["q", "dq"] if nq else []
        required += ["eso"] if k else []
        missing = [v for v in required if v not in ds.variables]
        if missing:
            raise ValueError(f"ds is not a complete flexarm result dataset (missing the variable(s) "
                             f"{', '.join(missing)})")

        def get(name: str, shape: tuple[int, ...]) -> FloatArray:
            if name in ds.variables:
                dims = VARIABLES[name][0]
                if tuple(sorted(ds[name].dims)) != tuple(sorted(dims)):
                    raise ValueError(f"variable {name!r} has the dimensions {ds[name].dims}, expected {dims}")
                return np.asarray(ds[name].transpose(*dims).values, dtype=np.float64)
            return np.zeros(shape)

        try:
            traj = trajectory_from_dict(json.loads(str(ds.attrs["trajectory"])))
        except ValueError as exc:
            raise ValueError(f"attribute 'trajectory' is not a trajectory written by flexarm "
                             f"({' '.join(str(exc).split())[:160]})") from None
        dt, control_period = number("dt"), number("control_period")
        user_attrs = {}
        for key, val in ds.attrs.items():
            if key in _RESERVED_ATTRS:
                continue
            user_attrs[key] = val.item() if isinstance(val, np.generic) else val
        return cls(
            t=t,
            theta=get("theta", (T, n)),
            dtheta=get("dtheta", (T, n)),
            q=get("q", (T, nq)),
            dq=get("dq", (T, nq)),
            theta_d=get("theta_d", (T, n)),
            theta_d_hat=get("theta_d_hat", (T, n)),
            dtheta_d_hat=get("dtheta_d_hat", (T, n)),
            ddtheta_d_hat=get("ddtheta_d_hat", (T, n)),
            eso=get("eso", (T, n, k)),
            tau_s=get("tau_s", (T, n)),
            tau_f=get("tau_f", (T, n)),
            tau_applied=get("tau_applied", (T, n)) if "tau_applied" in ds.variables else None,
            theta_measured=get("theta_measured", (T, n)) if "theta_measured" in ds.variables else None,
            q_measured=get("q_measured", (T, len(dlabels))) if "q_measured" in ds.variables else None,
            design_mode_labels=dlabels if "q_measured" in ds.variables else None,
            tip_deflection=get("tip_deflection", (T, n)),
            end_effector=get("end_effector", (T, 2)),
            controller=str(ds.attrs["controller"]),
            trajectory=traj,
            dt=dt,
            control_period=control_period,
            mode_labels=labels,
            attrs=user_attrs,
            signals={str(v)[len("signal_"):]: np.asarray(ds[v].values, dtype=np.float64)
                     for v in ds.data_vars if str(v).startswith("signal_")} or None,
        )

    def to_pandas(self) -> "pd.DataFrame":
        """Wide :class:`pandas.DataFrame` indexed by ``time`` (s).

        Columns, in order (``i`` = joint 1..n, ``j`` = ESO state 1..k):
        ``theta_i, dtheta_i, theta_d_i, theta_d_hat_i, dtheta_d_hat_i,
        ddtheta_d_hat_i``, the mode labels (``q11, q12, ...``), their rates
        (``dq11, ...``), ``eso_i_j``, ``tau_s_i, tau_f_i, tip_deflection_i,
        ee_x, ee_y``.  Units are those of :data:`VARIABLES` (not stored in
        the table).  Part signals (:attr:`signals`) are not in the table
        (they are in :meth:`to_xarray` and the NetCDF file).

        Returns
        -------
        pandas.DataFrame
        """
        import pandas as pd

        n = self.n_joints
        cols: dict[str, FloatArray] = {}
        for name in ("theta", "dtheta", "theta_d", "theta_d_hat", "dtheta_d_hat", "ddtheta_d_hat"):
            arr = getattr(self, name)
            for i in range(n):
                cols[f"{name}_{i + 1}"] = arr[:, i]
        for c, label in enumerate(self.mode_labels):
            cols[label] = self.q[:, c]
        for c, label in enumerate(self.mode_labels):
            cols[f"d{label}"] = self.dq[:, c]
        for i in range(n):
            for j in range(self.n_eso_states):
                cols[f"eso_{i + 1}_{j + 1}"] = self.eso[:, i, j]
        for name in ("tau_s", "tau_f", "tau_applied", "theta_measured", "tip_deflection"):
            arr = getattr(self, name)
            for i in range(n):
                cols[f"{name}_{i + 1}"] = arr[:, i]
        for c, label in enumerate(self.design_mode_labels):
            cols[f"qm_{label}"] = self.q_measured[:, c]
        cols["ee_x"] = self.end_effector[:, 0]
        cols["ee_y"] = self.end_effector[:, 1]
        if len(cols) != (
            6 * n + 2 * self.n_modes + n * self.n_eso_states + 5 * n + len(self.design_mode_labels) + 2
        ):  # pragma: no cover - only on label collisions
            raise ValueError("mode_labels collide with other column names")
        index = pd.Index(np.array(self.t), name="time")
        return pd.DataFrame({k: np.array(v) for k, v in cols.items()}, index=index)

    # ------------------------------------------------------------------
    # files
    # ------------------------------------------------------------------
    def save(self, path: str | os.PathLike[str]) -> None:
        """Write the result to ``path``.

        Parameters
        ----------
        path : str or path-like
            ``*.nc``: NetCDF-3 via xarray (``engine="scipy"``), readable
            with :func:`load_result`.  ``*.csv``: the :meth:`to_pandas`
            table (data only, no metadata); read it with
            ``pandas.read_csv(path, index_col="time")``.

        Raises
        ------
        ValueError
            For any other extension.
        """
        ext = os.path.splitext(os.fspath(path))[1].lower()
        if ext == ".nc":
            ds = self.to_xarray()
            empty = [d for d, size in ds.sizes.items() if size == 0]
            if empty:
                drop = [v for v in ds.variables if any(d in ds[v].dims for d in empty)]
                ds = ds.drop_vars(drop)
            ds.to_netcdf(path, engine="scipy")
        elif ext == ".csv":
            self.to_pandas().to_csv(path)
        else:
            raise ValueError(
                f"path must end in '.nc' (NetCDF) or '.csv'; got {os.fspath(path)!r}"
            )

    # ------------------------------------------------------------------
    # plotting
    # ------------------------------------------------------------------
    def plot(self, ax: Any = None) -> "Figure":
        """Plot angles vs. desired, tip deflections and torques.

        Delegates to :func:`flexarm.report.plotting.plot_result`.

        Parameters
        ----------
        ax : matplotlib Axes or sequence of 3 Axes, optional
            Target axes; a new figure with three panels if omitted, only the
            joint-angle panel if a single Axes is given.

        Returns
        -------
        matplotlib.figure.Figure
        """
        from flexarm.report.plotting import plot_result

        return plot_result(self, ax=ax)


def load_result(path: str | os.PathLike[str]) -> SimulationResult:
    """Read a result written by :meth:`SimulationResult.save` to a ``.nc`` file.

    Parameters
    ----------
    path : str or path-like
        NetCDF file.

    Returns
    -------
    SimulationResult

    Raises
    ------
    ValueError
        If ``path`` is not a ``.nc`` file (CSV files hold only the data
        table, without the metadata needed to rebuild a result), does not
        exist, or is not a NetCDF file of a result (the message names it).
    """
    import xarray as xr

    if not isinstance(path, (str, os.PathLike)):
        raise ValueError(f"path must be the path of a '.nc' file, got {path!r}")
    ext = os.path.splitext(os.fspath(path))[1].lower()
    if ext != ".nc":
        raise ValueError(
            f"path must be a '.nc' file written by SimulationResult.save; got {os.fspath(path)!r} "
            "(CSV tables carry no metadata: read them with pandas.read_csv(path, index_col='time'))"
        )
    if not os.path.isfile(path):
        raise ValueError(f"path = {os.fspath(path)!r} is not allowed: must be an existing '.nc' file")
    try:
        ds = xr.open_dataset(path, engine="scipy", decode_times=False, decode_timedelta=False)
    except (TypeError, ValueError, OSError, EOFError, IndexError, KeyError) as exc:  # scipy's reader on garbage
        text = " ".join(str(exc).split())[:160]
        raise ValueError(f"path = {os.fspath(path)!r} is not a NetCDF-3 file written by SimulationResult.save "
                         f"({type(exc).__name__}: {text})") from None
    with ds:
        ds.load()
        try:
            return SimulationResult.from_xarray(ds)
        except ValueError as exc:
            raise ValueError(f"{os.fspath(path)}: {exc}") from None
