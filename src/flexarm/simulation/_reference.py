"""[simulation] Plain NumPy/Python closed loop: the same composition as the compiled loop, through the parts' Python steps.

Written independently of the compiled loop (plain loops over samples, NumPy
linear algebra, each part's ``python_step``), for the tests -- the two agree to
1e-9 -- and as the *slow path*: a controller with a part that has no compiled
step runs here (:func:`flexarm.simulate` warns).  It can also integrate the
plant between control instants with a tight-tolerance variable-step solver
(DOP853), which gives the reference solution of the *same* sampled-data loop
used to measure the RK4 error.
"""

from __future__ import annotations

import numpy as np

from ..control.contract import BUS_FIELDS, Bus
from ..model import _reference as _dynamics_reference

__all__ = ["simulate_reference", "run_reference", "ReferenceController"]


def _limit(cmd, prev, tau_max, step_max):
    """Rate limit around the previous applied torque, then saturation."""
    return np.clip(np.clip(cmd, prev - step_max, prev + step_max), -tau_max, tau_max)


def _rk4(f, x, xd, dt):
    a1 = f(x, xd)
    a2 = f(x + 0.5 * dt * xd, xd + 0.5 * dt * a1)
    a3 = f(x + 0.5 * dt * (xd + 0.5 * dt * a1), xd + 0.5 * dt * a2)
    a4 = f(x + dt * (xd + 0.5 * dt * a2), xd + dt * a3)
    v1, v2, v3, v4 = xd, xd + 0.5 * dt * a1, xd + 0.5 * dt * a2, xd + dt * a3
    return x + dt / 6 * (v1 + 2 * v2 + 2 * v3 + v4), xd + dt / 6 * (a1 + 2 * a2 + 2 * a3 + a4)


def new_bus(n, nq):
    """A :class:`flexarm.controllers.Bus` of zero arrays for ``n`` joints and ``nq`` design-model coordinates."""
    Nd = n + nq
    shapes = {"(n, 3)": (n, 3), "(n,)": (n,), "(nq,)": (nq,), "(Nd, Nd)": (Nd, Nd), "(Nd,)": (Nd,)}
    return Bus(*(np.zeros(shapes[s]) for _, s, _ in BUS_FIELDS))


def controller_update(setup, bus, parts, k_ctrl, t):
    """One control instant of ``setup``'s controller on ``bus`` (measurements and ``ref`` already set).

    Runs the parts' Python steps in the order of :mod:`flexarm.control.contract`, the design-model
    evaluation, the actuator model and the ESO-input bookkeeping, exactly as the compiled loop.
    ``parts`` are the run's part arrays (tuples, updated in place).  Returns 0 or the failure status.
    """
    ctrl = setup.controller
    design = ctrl.design_arm
    ipar, fpar = setup.arg("ipar"), setup.arg("fpar")
    act_on, aware, needs = bool(ipar[3]), bool(ipar[4]), bool(ipar[6])
    Tc = fpar[1]
    tau_max, tau_rate = setup.arg("tau_max"), setup.arg("tau_rate")
    n = bus.v.shape[0]
    roles = ctrl.parts
    j = 0

    def run(j):
        role, part = roles[j]
        return bool(part.python_step(k_ctrl, t, bus, *parts[j]))

    while roles[j][0] == "prefilter":  # prefilter(s): each one shapes the previous one's output
        if j:
            bus.ref[:] = bus.r
        if not run(j):
            return 10 + j
        j += 1
    bus.xhat[:, 0] = bus.theta_m
    bus.xhat[:, 1] = bus.dtheta_m
    bus.xhat[:, 2] = 0.0
    bus.dq_hat[:] = bus.dq_m
    while roles[j][0] == "estimator":
        if not run(j):
            return 10 + j
        j += 1
    if needs:
        xs = design.configuration(bus.theta_m)
        vs = design.configuration(bus.xhat[:, 1])
        bus.M[:] = design.mass_matrix(xs)
        bus.H[:] = design.bias_forces(xs, vs)
    if not run(j):  # slow law
        return 10 + j
    dec = j + 1
    if not run(dec):
        return 10 + dec
    shortfall = np.zeros(n)
    if aware:
        limited = _limit(bus.tau_s, bus.tau, tau_max, tau_rate * Tc)
        shortfall = limited - bus.tau_s
        bus.tau_s[:] = limited
    if not run(dec + 1):  # fast law
        return 11 + dec
    cmd = bus.tau_s + bus.tau_f
    applied = _limit(cmd, bus.tau, tau_max, tau_rate * Tc) if act_on else cmd
    bus.tau[:] = applied
    bus.u_prev[:] = bus.v
    if aware:
        dtau = shortfall + applied - cmd
        if not ctrl.decoupling.python_inverse(k_ctrl, t, bus, dtau, *parts[dec]):
            return 30
        bus.u_prev[:] = bus.u_prev + dtau
    return 0


class ReferenceController:
    """The sampled-data controller of a loop set-up in plain Python, driven by measurements from any plant.

    Holds the sensor models' state (delay line), the parts' arrays and the signal bus of the
    :class:`flexarm.simulation.LoopSetup` it is built from; :meth:`update` runs one control
    instant from the true joint angles and rates and the design model's modal coordinates and
    rates (quantisation, noise and delay applied here, as in the compiled loop).
    :func:`run_reference` drives it with its own plant; the EXUDYN validation
    (``tests/exudyn_reference.py``) drives it with another.
    """

    def __init__(self, setup):
        a = setup.arg
        self.setup = setup
        self.ref, self.noise_theta, self.noise_q = a("ref"), a("noise_theta"), a("noise_q")
        self.delay = int(a("ipar")[5])
        self.Tc, self.quantum = float(a("fpar")[1]), float(a("fpar")[2])
        design = setup.controller.design_arm
        self.n = design.n_joints
        self.parts = [list(p) for p in setup.fresh_part_arrays()]
        self.bus = new_bus(self.n, design.n_modes)
        self.history = []  # measurements of past control instants (for the delay)
        self.k_ctrl = 0

    @property
    def tau(self) -> np.ndarray:
        """The torque applied until the next control instant (n,)."""
        return self.bus.tau

    def update(self, theta, dtheta, q_design, dq_design, t=None) -> int:
        """One control instant; returns 0 or the loop's failure status (``self.tau`` holds the torque)."""
        theta = np.array(theta, dtype=float)
        if self.quantum > 0:
            theta = self.quantum * np.floor(theta / self.quantum + 0.5)
        if self.noise_theta.shape[0]:
            theta = theta + self.noise_theta[self.k_ctrl]
        q_meas = np.array(q_design, dtype=float)
        if self.noise_q.shape[0]:
            q_meas = q_meas + self.noise_q[self.k_ctrl]
        self.history.append((theta, np.array(dtheta, dtype=float), q_meas, np.array(dq_design, dtype=float)))
        bus = self.bus
        bus.theta_m[:], bus.dtheta_m[:], bus.q_m[:], bus.dq_m[:] = self.history[max(self.k_ctrl - self.delay, 0)]
        bus.ref[:] = self.ref[self.k_ctrl]
        status = controller_update(self.setup, bus, self.parts, self.k_ctrl, self.k_ctrl * self.Tc if t is None else t)
        self.k_ctrl += 1
        return status

    def step(self, theta, dtheta, q_design, dq_design) -> np.ndarray:
        """:meth:`update`, raising ``FloatingPointError`` on a failure; returns a copy of the applied torque."""
        status = self.update(theta, dtheta, q_design, dq_design)
        if status:
            raise FloatingPointError(f"controller failed at control instant {self.k_ctrl - 1} (status {status})")
        return self.bus.tau.copy()


def run_reference(setup, dynamics="compiled", integrator="rk4", rtol=1e-11, atol=1e-12):
    """Run the loop of a :class:`flexarm.simulation.LoopSetup` in plain Python.

    Returns ``(status, step, x, xd, outputs)`` as the compiled loop (status codes of
    :mod:`flexarm.simulation._kernels`), ``outputs`` a dict of the saved rows: ``t, x, xd,
    td`` (shaped reference r), ``tau_s, tau_f, tau`` (applied), ``theta_m, q_m``
    (measured), ``signals`` (the parts' recorded signals by name) and ``eso`` if an
    estimator records one.

    Parameters
    ----------
    setup : LoopSetup
        From :func:`flexarm.simulation.prepare` (the same arrays the compiled loop gets).
    dynamics : {"compiled", "numpy"}
        Plant accelerations from ``FlexibleArm.accelerations`` or from the NumPy
        reference :func:`flexarm.model._reference.accelerations`.
    integrator : {"rk4", "dop853"}
        Fixed-step RK4 (as the compiled loop) or DOP853 between control instants.
    """
    from scipy.integrate import solve_ivp

    a = setup.arg
    Cq, ipar, fpar = a("Cq"), a("ipar"), a("fpar")
    x0, xd0, limits = a("x"), a("xd"), a("limits")
    n_steps, control_every, save_every = (int(v) for v in ipar[:3])
    dt, rate_limit = fpar[0], fpar[3]
    plant = setup.plant
    design = setup.controller.design_arm
    n = plant.n_joints
    nqd = design.n_modes
    if dynamics == "compiled":
        def acc(x, xd, tau):
            return plant.accelerations(x, xd, tau)
    elif dynamics == "numpy":
        def acc(x, xd, tau):
            return _dynamics_reference.accelerations(plant, x, xd, tau)
    else:
        raise ValueError(f"dynamics = {dynamics!r} must be 'compiled' or 'numpy'")
    if integrator not in ("rk4", "dop853"):
        raise ValueError(f"integrator = {integrator!r} must be 'rk4' or 'dop853'")
    ctrl = ReferenceController(setup)
    parts, bus = ctrl.parts, ctrl.bus
    x = np.array(x0, dtype=float)
    xd = np.array(xd0, dtype=float)
    keys = ("t", "x", "xd", "td", "tau_s", "tau_f", "tau", "theta_m", "q_m")
    rows = {k: [] for k in keys}
    sig_rows = {name: [] for name, _, _ in setup.signals}
    names = [list(p) for p in setup.part_arrays]
    status, step = 0, n_steps

    def finish():
        out = {k: np.array(v) for k, v in rows.items()}
        out["signals"] = {k: np.array(v) for k, v in sig_rows.items()}
        if "eso" in out["signals"]:
            out["eso"] = out["signals"]["eso"]
        return out

    for k in range(n_steps + 1):
        if k % control_every == 0:
            # sensors (quantise, add noise, delay: flexarm.simulation.sensing) and the controller
            st = ctrl.update(x[:n], xd[:n], Cq @ x[n:], Cq @ xd[n:], k * dt)
            if st:
                return st, k, x, xd, finish()
        if k % save_every == 0:
            for key, val in (("t", k * dt), ("x", x), ("xd", xd), ("td", bus.r), ("tau_s", bus.tau_s),
                             ("tau_f", bus.tau_f), ("tau", bus.tau), ("theta_m", bus.theta_m), ("q_m", bus.q_m)):
                rows[key].append(np.array(val, dtype=float))
            for name, j, key in setup.signals:
                sig_rows[name].append(np.array(parts[j][names[j].index(key)]))
        if k == n_steps:
            break
        try:
            if integrator == "rk4":
                x, xd = _rk4(lambda u, w: acc(u, w, bus.tau), x, xd, dt)
            else:
                N = x.size
                held = bus.tau.copy()
                sol = solve_ivp(lambda t, y: np.concatenate([y[N:], acc(y[:N], y[N:], held)]), (0.0, dt),
                                np.concatenate([x, xd]), method="DOP853", rtol=rtol, atol=atol)
                x, xd = sol.y[:N, -1].copy(), sol.y[N:, -1].copy()
        except FloatingPointError:
            return 3, k + 1, x, xd, finish()
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(xd))):
            return 1, k + 1, x, xd, finish()
        if np.any(np.abs(x) > limits) or np.any(np.abs(xd) > rate_limit):
            return 2, k + 1, x, xd, finish()
    return status, step, x, xd, finish()


def simulate_reference(setup, dynamics="compiled", integrator="rk4", rtol=1e-11, atol=1e-12):
    """Run the loop of ``setup`` in plain Python and return the saved rows (see :func:`run_reference`).

    Raises ``FloatingPointError`` if the run diverges (the compiled loop's statuses 1-3) and
    ``RuntimeError`` if a part fails.
    """
    status, step, _, _, out = run_reference(setup, dynamics, integrator, rtol, atol)
    if status in (1, 2, 3):
        raise FloatingPointError(f"reference loop diverged at t = {step * setup.dt:.6g} s (status {status})")
    if status:
        raise RuntimeError(f"reference loop stopped at step {step}: controller status {status}")
    return out
