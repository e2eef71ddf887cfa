"""Linear ESO: gains, discrete poles, disturbance estimation, discretisation
convergence against the continuous observer, validation.

Paper: Liu, Liu & Meng (2018), section 3.1 (ESO) and 4.1 (omega0 = 20).
"""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from flexarm.control import LinearESO, eso_gains
from flexarm.control._reference import charpoly_ref, zoh_matrices_ref


def test_gains_one_extended_state():
    w0 = 20.0
    assert np.allclose(eso_gains(w0, 3), [3 * w0, 3 * w0**2, w0**3],
                       rtol=1e-15)
    # paper: beta1 = 3 w0, beta2 = 3 w0^2, beta3 = w0^3 with w0 = 20
    assert np.array_equal(eso_gains(20, 3), [60.0, 1200.0, 8000.0])


@pytest.mark.parametrize("n", [1, 2, 3, 4, 5, 6])
def test_gains_place_all_continuous_poles_at_minus_omega0(n):
    w0 = 7.5
    beta = eso_gains(w0, n)
    assert np.allclose(beta, [math.comb(n, k) * w0**k
                              for k in range(1, n + 1)], rtol=1e-15)
    # characteristic polynomial of A - L C equals (s + w0)^n
    A = np.eye(n, k=1)
    C = np.eye(n)[0]
    got = charpoly_ref(A - np.outer(beta, C))
    want = np.poly(np.full(n, -w0))
    assert np.allclose(got, want, rtol=1e-12, atol=0)


@pytest.mark.parametrize("m", [1, 2, 3])
def test_continuous_matrices_and_state_space(m):
    eso = LinearESO(omega0=20.0, dt=5e-4, extended_states=m, b0=2.5)
    A, B, C, L = eso.continuous()
    n = 2 + m
    assert eso.n_states == n
    assert np.array_equal(A, np.eye(n, k=1))
    assert np.array_equal(B, 2.5 * np.eye(n)[1])
    assert np.array_equal(C, np.eye(n)[0])
    assert np.array_equal(L, eso_gains(20.0, n))
    import control  # here, not at collection (~2 s in every xdist worker)

    ss = eso.state_space()
    assert isinstance(ss, control.StateSpace)
    assert ss.ninputs == 2 and ss.noutputs == n
    assert list(ss.input_labels) == ["y", "u"]
    assert np.allclose(ss.A, A - np.outer(L, C))
    assert np.allclose(ss.B[:, 0], L) and np.allclose(ss.B[:, 1], B)
    assert np.allclose(ss.C, np.eye(n)) and np.allclose(ss.D, 0)
    # DC: constant y and u = 0 -> xhat = (y, 0, ..., 0)
    dc = control.dcgain(ss)
    assert np.allclose(dc[:, 0], np.eye(n)[0], atol=1e-9)


@pytest.mark.parametrize("m", [1, 2, 3])
@pytest.mark.parametrize("dt", [1e-4, 5e-4, 1e-2, 0.1])
def test_zoh_discrete_observer_poles(m, dt):
    w0 = 20.0
    eso = LinearESO(omega0=w0, dt=dt, extended_states=m, b0=1.7)
    Phi, Gamma, Lc = eso.discrete()
    n = 2 + m
    # Phi = expm(A dt) and Gamma = ZOH input matrix, closed form for a chain
    Phi_ref, Gamma_ref = zoh_matrices_ref(n, 1.7, dt)
    assert np.allclose(Phi, Phi_ref, rtol=1e-13, atol=1e-15)
    assert np.allclose(Gamma, Gamma_ref, rtol=1e-13, atol=1e-18)
    z0 = math.exp(-w0 * dt)
    M = Phi - np.outer(Lc, Phi[0])          # Phi - Lc C Phi
    assert np.allclose(M, eso.discrete_error_matrix(), rtol=0, atol=1e-15)
    # eigenvalues in z: an n-fold defective root is only resolved to
    # ~eps^(1/n) by any eigen-solver, hence the tolerance
    eig = np.linalg.eigvals(M)
    assert np.max(np.abs(eig - z0)) < 50 * np.finfo(float).eps ** (1.0 / n)
    # sharp check, well conditioned: delta form (M - I)/dt in coordinates
    # normalised by nu = min(w0, 1/dt) must have characteristic polynomial
    # (s - mu)^n with mu = (z0 - 1)/(nu dt), i.e. every z-root is z0.
    nu = min(w0, 1.0 / dt)
    tinv = nu ** np.arange(n, dtype=float)
    Mn = (M - np.eye(n)) / dt * tinv[None, :] / tinv[:, None] / nu
    mu = math.expm1(-w0 * dt) / (nu * dt)
    assert np.allclose(charpoly_ref(Mn), np.poly(np.full(n, mu)),
                       rtol=0, atol=1e-10)


def test_euler_discrete_observer_poles():
    eso = LinearESO(omega0=20.0, dt=1e-3, discretization="euler")
    M = eso.discrete_error_matrix()
    assert np.allclose(charpoly_ref(M), np.poly(np.full(3, 1 - 20.0 * 1e-3)),
                       atol=1e-12)
    beta, b0, h = eso.discrete()
    assert np.array_equal(beta, eso_gains(20.0, 3)) and b0 == 1.0 and h == 1e-3


def _double_integrator(f, b0, u, dt, x0):
    """Exact ZOH samples of x1' = x2, x2' = f + b0 u (constant f)."""
    x = np.zeros((u.size, 2))
    x[0] = x0
    for k in range(u.size - 1):
        acc = f + b0 * u[k]
        x[k + 1, 0] = x[k, 0] + dt * x[k, 1] + 0.5 * dt * dt * acc
        x[k + 1, 1] = x[k, 1] + dt * acc
    return x


@pytest.mark.parametrize("scheme", ["zoh", "euler"])
def test_disturbance_estimate_converges_and_faster_with_bandwidth(scheme):
    dt, f, b0 = 5e-4, -3.0, 2.0
    t = np.arange(0.0, 3.0 + dt / 2, dt)
    u = 0.5 * np.sin(2 * t)
    x = _double_integrator(f, b0, u, dt, [0.2, 0.0])
    i_fixed = int(round(0.5 / dt))
    errs = []
    for w0 in (10.0, 20.0, 40.0):
        xh = LinearESO(omega0=w0, dt=dt, b0=b0,
                       discretization=scheme).run(x[:, 0], u)
        errs.append(abs(xh[i_fixed, 2] - f))
        # ZOH observer matches the sampled plant exactly -> converges to
        # round-off; Euler keeps an O(dt) model-mismatch bias.
        tol = 1e-8 if scheme == "zoh" else 2e-3
        assert abs(xh[-1, 2] - f) < tol
        assert abs(xh[-1, 0] - x[-1, 0]) < tol
        assert abs(xh[-1, 1] - x[-1, 1]) < tol
    assert errs[0] > errs[1] > errs[2]
    assert errs[2] < 1e-3 * abs(f)


def _continuous_reference(w0, b0, T, Tu, dt_min, ucoarse, f, x0_plant, x0_obs):
    """Plant x1'' = f(t) + b0 u and the continuous ESO, integrated together
    with tight tolerances; u is held on a coarse grid of period Tu."""
    eso = LinearESO(omega0=w0, dt=dt_min, b0=b0)
    A, B, C, L = eso.continuous()
    Ao = A - np.outer(L, C)

    def rhs(t, z, uj):
        return np.concatenate([[z[1], f(t) + b0 * uj],
                               Ao @ z[2:] + B * uj + L * z[0]])

    per = int(round(Tu / dt_min))
    z = np.concatenate([x0_plant, x0_obs])
    out = [z.copy()]
    for j in range(int(round(T / Tu))):
        te = (j * per + np.arange(1, per + 1)) * dt_min
        sol = solve_ivp(rhs, (j * Tu, (j + 1) * Tu), z, method="DOP853",
                        rtol=1e-12, atol=1e-13, t_eval=te, args=(ucoarse(j),))
        assert sol.success
        out.extend(sol.y.T)
        z = sol.y[:, -1].copy()
    return np.array(out)


def test_discrete_observers_converge_to_continuous_observer():
    """Both schemes -> continuous observer as dt -> 0, observed order ~1.

    The plant (time-varying disturbance f(t) = 2 + sin 3t, so the ESO has a
    non-zero estimation error) and the continuous ESO are driven by the same
    held input; the discrete observers receive the samples y_k = x1(t_k) and
    u_{k-1}.  The error is max_k |xhat_k - xhat(t_k)|, per state.
    Measured orders (dt = 2e-3 ... 1.25e-4): zoh ~0.97-1.00,
    euler ~1.00-1.03.
    """
    w0, b0, T, Tu = 20.0, 2.0, 1.0, 0.05
    dts = [2e-3, 1e-3, 5e-4, 2.5e-4, 1.25e-4]

    def ucoarse(j):
        return math.cos(5.0 * j * Tu)

    x0_obs = np.array([0.3, 0.0, 0.0])
    Z = _continuous_reference(w0, b0, T, Tu, dts[-1], ucoarse,
                              lambda t: 2.0 + math.sin(3.0 * t),
                              np.array([0.3, -0.5]), x0_obs)
    for scheme in ("zoh", "euler"):
        errs = []
        for dt in dts:
            s = int(round(dt / dts[-1]))
            Zs = Z[::s]
            k = np.arange(Zs.shape[0])
            u = np.array([ucoarse(j) for j in (k * s) // int(round(Tu / dts[-1]))])
            xh = LinearESO(omega0=w0, dt=dt, b0=b0,
                           discretization=scheme).run(Zs[:, 0], u, x0=x0_obs)
            errs.append(np.abs(xh - Zs[:, 2:]).max(axis=0))
        errs = np.array(errs)
        order = np.log2(errs[:-1] / errs[1:])
        assert np.all(errs[1:] < errs[:-1]), scheme
        assert np.all((order > 0.9) & (order < 1.1)), (scheme, order)
        # finest grid: the disturbance estimate is within 0.2 % of its range
        assert errs[-1, 2] < 5e-3


def test_run_index_convention():
    """Row 0 is x0; row 1 uses y[1] (zoh) or y[0] (euler) and u[0]."""
    y = np.array([0.0, 1.0, 0.5])
    u = np.array([2.0, -1.0, 99.0])
    x0 = np.array([0.1, 0.2, 0.3])
    z = LinearESO(omega0=20.0, dt=1e-2)
    Phi, Gamma, Lc = z.discrete()
    xz = z.run(y, u, x0=x0)
    xbar = Phi @ x0 + Gamma * u[0]
    assert np.array_equal(xz[0], x0)
    assert np.allclose(xz[1], xbar + Lc * (y[1] - xbar[0]), rtol=1e-14)
    e = LinearESO(omega0=20.0, dt=1e-2, discretization="euler")
    A, B, C, L = e.continuous()
    xe = e.run(y, u, x0=x0)
    assert np.allclose(xe[1], x0 + 1e-2 * (A @ x0 + B * u[0]
                                           + L * (y[0] - x0[0])), rtol=1e-14)
    # u[-1] is never used
    u2 = u.copy()
    u2[-1] = -5.0
    assert np.array_equal(z.run(y, u2, x0=x0), xz)
    assert np.array_equal(e.run(y, u2, x0=x0), xe)
    # default x0 = (y[0], 0, 0)
    assert np.array_equal(z.run(y + 3, u)[0], [3.0, 0.0, 0.0])


# --------------------------------------------------------------------------
# validation
# --------------------------------------------------------------------------


@pytest.mark.parametrize("field, bad", [
    ("omega0", 0.0), ("omega0", -1.0), ("omega0", np.nan), ("omega0", "a"),
    ("dt", 0.0), ("dt", np.inf), ("dt", None),
    ("extended_states", 0), ("extended_states", 1.5),
    ("extended_states", True), ("extended_states", "1"),
    ("b0", 0.0), ("b0", np.nan), ("b0", np.inf),
    ("discretization", "tustin"), ("discretization", None),
])
def test_eso_invalid_parameters(field, bad):
    kw = dict(omega0=20.0, dt=5e-4)
    kw[field] = bad
    with pytest.raises(ValueError, match=field):
        LinearESO(**kw)


def test_euler_unstable_step_rejected():
    with pytest.raises(ValueError, match="omega0"):
        LinearESO(omega0=20.0, dt=0.1, discretization="euler")
    LinearESO(omega0=20.0, dt=0.1)   # zoh is stable for any dt


@pytest.mark.parametrize("field, args", [
    ("omega0", (0.0, 3)), ("omega0", (np.nan, 3)),
    ("n_states", (20.0, 0)), ("n_states", (20.0, 2.5)),
])
def test_eso_gains_invalid(field, args):
    with pytest.raises(ValueError, match=field):
        eso_gains(*args)


def test_eso_invalid_run_inputs():
    eso = LinearESO(omega0=20.0, dt=5e-4)
    with pytest.raises(ValueError, match="u"):
        eso.run(np.zeros(5), np.zeros(4))
    with pytest.raises(ValueError, match="y"):
        eso.run(np.zeros((5, 2)), np.zeros((5, 2)))
    with pytest.raises(ValueError, match="y"):
        eso.run([0.0, np.nan], [0.0, 0.0])
    with pytest.raises(ValueError, match="x0"):
        eso.run(np.zeros(5), np.zeros(5), x0=np.zeros(2))


def test_eso_frozen_keyword_only():
    eso = LinearESO(omega0=20.0, dt=5e-4)
    with pytest.raises(AttributeError):
        eso.omega0 = 3.0
    with pytest.raises(TypeError):
        LinearESO(20.0, 5e-4)
