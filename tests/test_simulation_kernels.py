"""Tests of flexarm.simulation._kernels: the generated plant step against RK4 around the dynamics kernel."""

import copy

import numpy as np
import pytest

import flexarm
from flexarm.model import _kernels as dk
from flexarm.simulation import _kernels as sk
from flexarm.simulation import _loopgen
from flexarm.simulation import _reference as ref_loop


def _reference_advance(x, xd, tau, dt, plant, stiff, bufs, stage, limits, rate_limit):
    """The plant step written as the reference loop's RK4 in NumPy (``flexarm.simulation._reference._rk4``) around
    four calls of ``accelerations_k`` (the form before the dynamics were pasted into the stages; each call is the
    plant step's first stage at the stage state, a step of zero length), then the divergence checks.  The same
    operations in the same order as the compiled stages (numba contracts nothing into FMA without fastmath), so bit
    for bit; the four accelerations land in ``stage[2:6]``."""
    M, H, rhs, L, work = bufs
    rows, oks = iter(stage[2:6]), []

    def accelerations(xs, vs):
        out = next(rows)
        oks.append(dk.accelerations_k(xs, vs, tau, *plant, stiff, M, H, rhs, L, work, out))
        return out

    x[:], xd[:] = ref_loop._rk4(accelerations, x, xd, dt)
    if not all(oks):
        return 3
    for r in range(x.shape[0]):
        if not (np.isfinite(x[r]) and np.isfinite(xd[r])):
            return 1
        if abs(x[r]) > limits[r] or abs(xd[r]) > rate_limit:
            return 2
    return 0


def _chain(n, modes, fore):
    links = [flexarm.Link(length=0.9 - 0.1 * i, density=2.0 - 0.3 * i, rigidity=2.0e3 / (i + 1), tip_mass=0.5 / (i + 1),
                          tip_inertia=1e-3) for i in range(n)]
    return flexarm.FlexibleArm(links, modes=list(modes), hub_inertia=[0.5 / (i + 1) for i in range(n)],
                               rotor_inertia=[1e-4] * n, gear_ratio=[30.0] * n, gravity=(0.0, -9.81),
                               geometric_nonlinearity=fore, damping_ratio=0.01)


def _bufs(N):
    return (np.empty((N, N)), np.empty(N), np.empty(N), np.empty((N, N)), np.empty((dk.WORK_ROWS, N)))


# mode counts with generated code (two links of 2 or 3 modes: dk.SPECIALISED_MODES) and without (the generic
# loops), with and without foreshortening
@pytest.mark.parametrize("modes, fore", [((2, 2), False), ((2, 2), True), ((3, 3), False), ((3, 3), True),
                                         ((3, 3, 3), False), ((1, 3), True), ((2, 1, 2), False)])
def test_plant_step_is_bitwise_rk4_around_the_dynamics_kernel(modes, fore):
    assert (tuple(modes) in dk.SPECIALISED_MODES) == (len(modes) == 2 and modes[0] == modes[1] > 1)
    arm = _chain(len(modes), modes, fore)
    a = arm.arrays
    N, n = arm.n_coordinates, arm.n_joints
    rng = np.random.default_rng(len(modes) * 10 + sum(modes) + fore)
    plant = a.dynamics_args()
    for trial in range(4):
        x = rng.normal(0.0, 0.6, N)
        x[n:] *= 0.02
        xd = rng.normal(0.0, 1.0, N)
        tau = rng.normal(0.0, 2.0, n)
        states = []
        for step in (sk.advance_k, _reference_advance):
            xs, xds = x.copy(), xd.copy()
            stage = np.zeros((6, N))
            codes = [step(xs, xds, tau, 5e-4, plant, a.stiff, _bufs(N), stage, np.full(N, 1e3), 1e7)
                     for _ in range(25)]
            states.append((xs, xds, stage[2:].copy(), codes))
        new, ref = states
        assert new[3] == ref[3] == [0] * 25
        assert new[0].tobytes() == ref[0].tobytes() and new[1].tobytes() == ref[1].tobytes()
        assert new[2].tobytes() == ref[2].tobytes()  # the four stages' accelerations too
        assert not np.array_equal(new[0], x)  # the step moved the state


@pytest.mark.parametrize("modes", [(2, 2), (1, 3)])
def test_a_step_of_zero_length_evaluates_the_accelerations_and_keeps_the_state(modes):
    # what accelerations_k (FlexibleArm.accelerations) reads: the four stages at the state itself, the same values,
    # the state unchanged bit for bit; the NumPy reference's accelerations to round-off
    from flexarm.model import _reference as dyn_ref

    arm = _chain(len(modes), modes, True)
    a = arm.arrays
    N, n = arm.n_coordinates, arm.n_joints
    rng = np.random.default_rng(7)
    x, xd, tau = rng.normal(0.0, 0.5, N), rng.normal(0.0, 1.0, N), rng.normal(0.0, 2.0, n)
    x[n:] *= 0.02
    xs, vs, stage = x.copy(), xd.copy(), np.full((6, N), np.nan)
    assert sk.advance_k(xs, vs, tau, 0.0, a.dynamics_args(), a.stiff, _bufs(N), stage, np.full(N, np.inf), np.inf) == 0
    assert xs.tobytes() == x.tobytes() and vs.tobytes() == xd.tobytes()
    assert np.all(np.isfinite(stage[2]))
    for row in stage[3:]:
        assert row.tobytes() == stage[2].tobytes()
    x0, xd0 = x.copy(), xd.copy()
    xdd = arm.accelerations(x, xd, tau)
    assert xdd.tobytes() == stage[2].tobytes() and x.tobytes() == x0.tobytes() and xd.tobytes() == xd0.tobytes()
    expect = dyn_ref.accelerations(arm, x, xd, tau)
    np.testing.assert_allclose(xdd, expect, rtol=0, atol=1e-10 * np.abs(expect).max())
    # a state at which the mass matrix cannot be factorised is refused
    bad = x.copy()
    bad[0] = np.nan
    assert not dk.accelerations_k(bad, xd, tau, *a.dynamics_args(), a.stiff, *_bufs(N), np.empty(N))


def test_plant_step_reports_what_diverged_as_the_reference_does():
    arm = _chain(2, (2, 2), False)
    a = arm.arrays
    N = arm.n_coordinates
    limits = np.full(N, 1e3)
    for x, xd, rate_limit, want in ((np.full(N, np.nan), np.zeros(N), 1e7, 3),  # NaN angles: M fails first
                                    (np.r_[0.1, 0.1, np.zeros(N - 2)], np.r_[1e200, np.zeros(N - 1)], 1e7, 3),
                                    (np.r_[0.1, 0.1, np.zeros(N - 2)], np.r_[20.0, np.zeros(N - 1)], 10.0, 2),
                                    (np.r_[2e3, 0.1, np.zeros(N - 2)], np.zeros(N), 1e7, 2)):
        got = [step(x.copy(), xd.copy(), np.zeros(2), 5e-4, a.dynamics_args(), a.stiff, _bufs(N), np.zeros((6, N)),
                    limits, rate_limit) for step in (sk.advance_k, _reference_advance)]
        assert got == [want, want]


def test_plant_step_name_follows_the_dynamics_source():
    """The cached plant step is named after a hash of its source and of the model's kernel file (numba's cache
    checks only the stamp of the file the function is attributed to)."""
    assert sk.advance_k.__name__.startswith("advance_k_")
    src = dk._advance_source("f")
    assert src.count("for rk_stage in range(4):") == 1
    # every line of the dynamics kernel's body is in the plant step, in order, one indentation deeper
    body = dk._accelerations_body()
    lines = src.splitlines()
    start = lines.index("    " + body[0])
    assert lines[start:start + len(body)] == ["    " + line for line in body]


def _reference_design_model(theta_m, xhat, design, M, H, xs, vs, work):
    """The design-model evaluation written out: the state set in NumPy, then the compiled full ``mass_bias_k`` at
    that undeformed state (zero modal coordinates and rates)."""
    xs[:] = 0.0
    vs[:] = 0.0
    n = theta_m.shape[0]
    xs[:n] = theta_m
    vs[:n] = xhat[:, 1]
    dk.mass_bias_k(xs, vs, *design, M, H, work)


def test_design_model_source_is_the_slow_mass_bias_statements():
    """The design model pastes the statements of slow_mass_bias_k (generated rigid code per shape, mass_bias_k
    otherwise) after setting the state, in order, at their indentation."""
    assert sk.design_model_k.__name__.startswith("design_model_k_")
    body = dk._slow_mass_bias_body()
    lines = sk._design_model_source("f").splitlines()
    start = lines.index(body[0])
    assert lines[start:start + len(body)] == list(body)
    assert body[-1].strip() == f"mass_bias_k({dk._SLOW_ARGS})"
    head = lines[:start]
    assert head.count("        xs[i] = theta_m[i]") == 1 and head.count("        vs[i] = xhat[i, 1]") == 1


@pytest.mark.parametrize("modes", [(2, 2), (3, 3), (3, 3, 3), (1, 3), (2, 1, 2)])
def test_design_model_is_the_mass_matrix_and_bias_of_the_undeformed_arm(modes):
    # generated rigid code for (2, 2) and (3, 3): the full kernel's values to round-off; the other shapes call the
    # full kernel itself, so bit for bit
    arm = _chain(len(modes), modes, False)
    design = arm.arrays.dynamics_args()
    N, n = arm.n_coordinates, arm.n_joints
    rng = np.random.default_rng(sum(modes))
    generated = tuple(modes) in dk.SPECIALISED_MODES
    for trial in range(5):
        theta, xhat = rng.normal(0.0, 1.0, n), rng.normal(0.0, 2.0, (n, 3))
        out = []
        for kern in (sk.design_model_k, _reference_design_model):
            M, H = np.full((N, N), np.nan), np.full(N, np.nan)
            kern(theta, xhat, design, M, H, np.empty(N), np.empty(N), np.empty((dk.WORK_ROWS, N)))
            out.append((M, H))
        assert np.all(np.isfinite(out[0][0])) and np.all(np.isfinite(out[0][1]))
        if generated:
            np.testing.assert_allclose(out[0][0], out[1][0], rtol=0, atol=1e-13 * np.abs(out[1][0]).max())
            np.testing.assert_allclose(out[0][1], out[1][1], rtol=0, atol=1e-13 * max(1.0, np.abs(out[1][1]).max()))
        else:
            assert out[0][0].tobytes() == out[1][0].tobytes() and out[0][1].tobytes() == out[1][1].tobytes()
        # and they are the mass matrix and bias of the undeformed arm at (theta, dtheta) (model API, NumPy-level)
        x, xd = np.zeros(N), np.zeros(N)
        x[:n], xd[:n] = theta, xhat[:, 1]
        np.testing.assert_allclose(out[0][0], arm.mass_matrix(x), rtol=1e-12, atol=1e-12)


# ------------------------------------------------------------------------ the bookkeeping kernels pasted into the loop
def _bookkeeping_arguments(name, rng):
    """Arguments of one call of the bookkeeping kernel ``name`` (2 joints, 3 design and 4 plant modes)."""
    n, nqd, nqp = 2, 3, 4
    Nd = n + nqd
    vec = lambda *shape: rng.normal(size=shape)  # noqa: E731
    if name == "measure_k":
        return [7, vec(n + nqp), vec(n + nqp), vec(nqd, nqp), 0.01, vec(9, n), vec(9, nqd), 3, vec(4, 2 * Nd),
                vec(n), vec(n), vec(nqd), vec(nqd)]
    if name == "estimator_defaults_k":
        return [vec(n), vec(n), vec(nqd), vec(n, 3), vec(nqd)]
    if name == "limit_slow_k":
        return [10 * vec(n), vec(n), np.array([3.0, 2.0]), np.array([500.0, 800.0]), 5e-4, vec(n)]
    if name == "actuate_k":
        return [True, True, 10 * vec(n), vec(n), vec(n), np.array([3.0, 2.0]), np.array([500.0, 800.0]), 5e-4, vec(n)]
    if name == "save_k":
        bus = ref_loop.new_bus(n, nqd)
        for a in bus:
            a[...] = rng.normal(size=a.shape)
        rows = 5
        outs = (vec(rows), vec(rows, n + nqp), vec(rows, n + nqp), vec(rows, n, 3), vec(rows, n), vec(rows, n),
                vec(rows, n), vec(rows, n), vec(rows, nqd))
        return [2, 0.25, vec(n + nqp), vec(n + nqp), bus, outs]
    if name == "record_k":
        return [vec(6), vec(4, 6), 3]
    raise AssertionError(name)


@pytest.mark.parametrize("name", _loopgen._PASTED_KERNELS)
def test_pasted_statements_of_a_bookkeeping_kernel_do_what_its_call_does(name):
    """The generated loop runs these kernels as their statements pasted into its source
    (flexarm.simulation._loopgen._kernel_statements): run as Python, with the arguments bound as the loop binds them
    (plain names, and expressions such as ``bus.theta_m`` or ``sig_src[0]``), they change every array exactly as a
    call of the compiled kernel does."""
    lg = _loopgen
    kernel = getattr(sk, name)
    rng = np.random.default_rng(len(name))
    args = _bookkeeping_arguments(name, rng)
    called, pasted = copy.deepcopy(args), copy.deepcopy(args)
    kernel(*called)
    # every other argument as an expression (``args[i]``), the rest as plain names
    ns = {"np": np, "args": pasted, "_borrow": lambda a: a, "borrow_all": lambda t: t,
          "_limit_torque": sk._limit_torque.py_func}
    exprs = []
    for i, a in enumerate(pasted):
        if i % 2:
            exprs.append(f"args[{i}]")
        else:
            ns[f"a{i}"] = a
            exprs.append(f"a{i}")
    text = lg._kernel_statements(kernel, exprs, 0, "_p_")
    assert "_p_" in text or name == "record_k"
    exec(compile(text, f"<pasted {name}>", "exec"), ns)

    def arrays(a):
        if isinstance(a, np.ndarray):
            return [a]
        if isinstance(a, tuple):
            return [x for e in a for x in arrays(e)]
        return []

    got, want = [x for a in pasted for x in arrays(a)], [x for a in called for x in arrays(a)]
    assert len(got) == len(want) > 0
    for g, w in zip(got, want):
        np.testing.assert_array_equal(g, w)
    assert any(not np.array_equal(c, o) for a, b in zip(called, args) for c, o in zip(arrays(a), arrays(b)))


def test_a_kernel_with_a_return_statement_is_not_pasted():
    lg = _loopgen
    with pytest.raises(ValueError, match="return statement"):
        lg._kernel_statements(sk._limit_torque, ["a", "b", "c", "d"], 4, "_p_")
    with pytest.raises(ValueError, match="3 arguments for 6 parameters"):
        lg._kernel_statements(sk.limit_slow_k, ["a", "b", "c"], 4, "_p_")
