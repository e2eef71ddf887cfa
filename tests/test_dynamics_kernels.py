"""Compiled dynamics kernels: generated (specialised) vs generic code paths, failure returns,
scratch handling, and the absence of reference counting in compiled kernels.  The production accelerations,
``accelerations_k``, are the plant step's statements (evaluated through it with a zero step)."""

import dataclasses

import numpy as np
import pytest
from numba import njit

import flexarm
from flexarm.model import _kernels as k
from flexarm.model import _reference as ref
from conftest import random_state, slow_mass_bias, three_link_arm

# one extra kernel with generated code for more shapes (and no generic assembly, which the production kernel runs
# for them): three links with unequal mode counts, one link.  (1, 2, 1) rather than conftest's (2, 3, 1): still a
# chain of three links and unequal counts, and the kernel compiles in a fifth less CPU time (25.8 against 32.1 s,
# one pair on a busy host)
EXTRA_SHAPES = ((1, 2, 1), (2,))


def three_link(**kwargs):
    """conftest's three-link arm with the extra kernel's three-link mode counts."""
    return three_link_arm(**kwargs).replace(modes=list(EXTRA_SHAPES[0]))


SPECIALISED_ARMS = {
    "liu2018": lambda: flexarm.cases.liu2018(),
    "liu2018_gravity_damped_hubs": lambda: flexarm.cases.liu2018(damping_ratio=0.03).replace(
        gravity=[1.5, -9.81], hub_inertia=[0.2, 0.1]),
    "liu2018_geared_gravity": lambda: flexarm.cases.liu2018(damping_ratio=0.01).replace(
        gravity=[0.5, -9.81], hub_inertia=[0.2, 0.1], rotor_inertia=[1e-3, 2e-4], gear_ratio=[100.0, -160.0]),
    "deluca_3_modes": lambda: flexarm.cases.deluca_siciliano1991(modes=3),
    "deluca_3_modes_geared": lambda: flexarm.cases.deluca_siciliano1991(modes=3).replace(
        rotor_inertia=[1e-5, 2e-6], gear_ratio=[50.0, 80.0]),
    "three_link": lambda: three_link(gravity=[0.0, -9.81], damping_ratio=0.02),
    "three_link_geared": lambda: three_link(gravity=[0.3, -9.81], damping_ratio=0.02, boundary="carried").replace(
        rotor_inertia=[2e-5, 1e-5, 5e-6], gear_ratio=[50.0, -30.0, 20.0]),
    "one_link": lambda: flexarm.FlexibleArm(
        [flexarm.Link(length=0.8, density=1.5, rigidity=20.0, tip_mass=0.4, tip_inertia=0.003)],
        modes=2, gravity=[0.3, -9.81], hub_inertia=[0.05]),
}
# the same with foreshortening (geometric_nonlinearity): the generated code's "if fsh:" blocks
SPECIALISED_ARMS.update({f"{name}_fore": (lambda make: lambda: make().replace(geometric_nonlinearity=True))(make)
                         for name, make in list(SPECIALISED_ARMS.items())})


@pytest.fixture(scope="module")
def extra_kernel():
    # generated code for the extra shapes only (the production kernel, compared below too, has SPECIALISED_MODES),
    # without the generic loops: the production kernel runs them for these shapes.  Uncached, so that its LLVM IR
    # can be read (test_no_reference_counting_in_compiled_kernels): from a cold cache the same compilation either way
    return k._accelerations_kernel(EXTRA_SHAPES, cache=False, generic=False)


def kernels_for(arm, extra_kernel):
    """The kernels that compute ``arm``'s accelerations, generated code first: for the shapes of EXTRA_SHAPES the
    extra kernel's generated code and the production kernel's generic assembly; for SPECIALISED_MODES the production
    kernel alone: its generated code (production never runs the generic assembly on those shapes, but for the
    foreshortened arms of the shapes not in FORESHORTENING_MODES; it is tested on every other shape, here and in
    tests/test_simulation_kernels.py, tests/test_foreshortening.py)."""
    shape = tuple(arm.modes)
    assert (shape in k.SPECIALISED_MODES) != (shape in EXTRA_SHAPES), shape
    return (extra_kernel, k.accelerations_k) if shape in EXTRA_SHAPES else (k.accelerations_k,)


def test_the_extra_kernel_serves_its_shapes_only(extra_kernel):
    """Without the generic loops an arm of another shape is refused (``False``), not computed from wrong indices."""
    arm = SPECIALISED_ARMS["liu2018"]()
    x, xd = random_state(arm, np.random.default_rng(10))
    ok, xdd = call(extra_kernel, arm, x, xd, np.zeros(arm.n_joints))
    assert not ok and np.all(np.isnan(xdd))
    assert call(k.accelerations_k, arm, x, xd, np.zeros(arm.n_joints))[0]


def call(kernel, arm, x, xd, tau, arrays=None, fill=np.nan):
    """Run an accelerations kernel with scratch buffers full of ``fill``."""
    a = arm.arrays if arrays is None else arrays
    N = arm.n_coordinates
    bufs = (np.full((N, N), fill), np.full(N, fill), np.full(N, fill), np.full((N, N), fill),
            np.full((k.WORK_ROWS, N), fill))
    xdd = np.full(N, fill)
    ok = kernel(x, xd, tau, *a.dynamics_args(), a.stiff, *bufs, xdd)
    return ok, xdd


def test_liu2018_is_specialised():
    assert (2, 2) in k.SPECIALISED_MODES and (3, 3) in k.SPECIALISED_MODES
    # the foreshortening terms generated for (2, 2) only (the default arm's and liu2018's shape): a foreshortened
    # 2 x 3 arm takes the generic loops (test_generated_and_generic_match_reference[deluca_3_modes_fore])
    assert k.FORESHORTENING_MODES == ((2, 2),)
    body = "\n".join(k._accelerations_body())
    branches = body.split("    elif ")
    assert "fore2.shape[0] == 0" not in branches[0] and "fsh" in branches[0]  # (2, 2): with the terms
    assert branches[1].startswith("fore2.shape[0] == 0 and") and "fsh" not in branches[1].split("    else:")[0]


@pytest.mark.parametrize("name", list(SPECIALISED_ARMS))
def test_generated_and_generic_match_reference(name, extra_kernel):
    arm = SPECIALISED_ARMS[name]()
    assert tuple(arm.modes) in k.SPECIALISED_MODES + EXTRA_SHAPES  # generated code in accelerations_k or extra
    rng = np.random.default_rng(11)
    for _ in range(4):
        x, xd = random_state(arm, rng)
        tau = rng.normal(size=arm.n_joints)
        expect = ref.accelerations(arm, x, xd, tau)
        tol = 1e-12 * np.linalg.cond(arm.mass_matrix(x)) * np.abs(expect).max()
        for kernel in kernels_for(arm, extra_kernel):  # generated code, then the generic assembly
            ok, xdd = call(kernel, arm, x, xd, tau)
            assert ok
            assert np.abs(xdd - expect).max() <= tol


def test_generated_code_keeps_general_tip_values(extra_kernel):
    # phi(l) = 1 for the shipped modes, but the kernels must not rely on it
    arm = three_link(gravity=[0.2, -9.81])
    generated, generic_kernel = kernels_for(arm, extra_kernel)
    assert generated is extra_kernel
    a = arm.arrays
    rng = np.random.default_rng(12)
    arrays = dataclasses.replace(a, tip=a.tip * rng.uniform(0.5, 1.5, size=a.tip.shape))
    x, xd = random_state(arm, rng)
    tau = rng.normal(size=arm.n_joints)
    ok1, a1 = call(extra_kernel, arm, x, xd, tau, arrays)
    ok2, a2 = call(generic_kernel, arm, x, xd, tau, arrays)
    assert ok1 and ok2
    assert np.abs(a1 - a2).max() <= 1e-12 * np.linalg.cond(arm.mass_matrix(x)) * np.abs(a2).max()
    assert np.abs(a1 - call(generic_kernel, arm, x, xd, tau)[1]).max() > 1e-6 * np.abs(a2).max()


@pytest.mark.parametrize("fore", [False, True])
@pytest.mark.parametrize("fill", [0.0, np.nan, 1e300])
def test_scratch_contents_do_not_matter(fill, fore, extra_kernel):
    arm = three_link(gravity=[0.0, -9.81], damping_ratio=0.02).replace(geometric_nonlinearity=fore)
    rng = np.random.default_rng(13)
    x, xd = random_state(arm, rng)
    tau = rng.normal(size=arm.n_joints)
    for kernel in kernels_for(arm, extra_kernel):
        ok, xdd = call(kernel, arm, x, xd, tau, fill=fill)
        ok0, xdd0 = call(kernel, arm, x, xd, tau, fill=0.0)
        assert ok and ok0
        np.testing.assert_array_equal(xdd, xdd0)
    M = np.full((arm.n_coordinates,) * 2, fill)
    H = np.full(arm.n_coordinates, fill)
    k.mass_bias_k(x, xd, *arm.arrays.dynamics_args(), M, H, np.full((k.WORK_ROWS, arm.n_coordinates), fill))
    Mr, Hr = ref.mass_bias(arm, x, xd)
    assert np.abs(M - Mr).max() <= 1e-12 * np.abs(Mr).max()
    assert np.abs(H - Hr).max() <= 1e-12 * np.abs(Hr).max()


@pytest.mark.parametrize("name", ["liu2018", "three_link", "liu2018_gravity_damped_hubs_fore", "three_link_fore"])
@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_non_finite_configuration_fails(name, bad, extra_kernel):
    arm = SPECIALISED_ARMS[name]()
    rng = np.random.default_rng(14)
    for i in range(arm.n_coordinates):
        x, xd = random_state(arm, rng)
        x[i] = bad
        for kernel in kernels_for(arm, extra_kernel):
            assert not call(kernel, arm, x, xd, np.zeros(arm.n_joints))[0]


@pytest.mark.parametrize("name", ["liu2018", "three_link"])
@pytest.mark.parametrize("field, value", [("jhub", -1e3), ("jrot", -1e3), ("w", np.nan), ("c2", -1e4)])
def test_not_positive_definite_fails(name, field, value, extra_kernel):
    arm = SPECIALISED_ARMS[name]()
    a = arm.arrays
    arrays = dataclasses.replace(a, **{field: np.full_like(getattr(a, field), value)})
    x, xd = random_state(arm, np.random.default_rng(15))
    for kernel in kernels_for(arm, extra_kernel):
        assert not call(kernel, arm, x, xd, np.zeros(arm.n_joints), arrays)[0]


@pytest.mark.slow
def test_no_reference_counting_in_compiled_kernels(extra_kernel):
    # numba's incref/decref of ~25 array arguments cost more than the dynamics itself
    arm = flexarm.cases.liu2018()
    x, xd = random_state(arm, np.random.default_rng(16))
    # uncached kernels, to read their LLVM IR: the extra kernel's generated shapes (the argument handling that
    # matters is the kernel's entry, the same for every shape: the production kernel's is generated by the same
    # code) and mass_bias_k, whose generic assembly (_assemble, inlined) is the bulk of the generic branch
    call(extra_kernel, arm, x, xd, np.zeros(arm.n_joints))
    mass_bias = njit(**dict(k._OPTS, cache=False))(k.mass_bias_k.py_func)
    N = arm.n_coordinates
    mass_bias(x, xd, *arm.arrays.dynamics_args(), np.empty((N, N)), np.empty(N), np.empty((k.WORK_ROWS, N)))
    for disp in (extra_kernel, mass_bias):
        assert len(disp.signatures) == 1  # one compiled signature: the IR read is the one every call runs
        ir = disp.inspect_llvm(disp.signatures[0])
        names = [(d.split("(")[0].split("@")[-1], d) for d in ir.split("\ndefine ")[1:]]
        bodies = [d for name, d in names if not name.startswith(("_ZN7cpython", "cfunc", "NRT_"))]
        assert bodies
        for body in bodies:
            assert "@NRT_incref(" not in body and "@NRT_decref(" not in body


def test_cholesky_solve_k():
    rng = np.random.default_rng(17)
    N = 7
    A = rng.normal(size=(N, N))
    A = A @ A.T + N * np.eye(N)
    b = rng.normal(size=N)
    L = np.empty((N, N))
    out = np.empty(N)
    assert k.cholesky_solve_k(A, b, L, out)
    np.testing.assert_allclose(A @ out, b, atol=1e-12)
    np.testing.assert_allclose(np.tril(L, -1) + np.diag(1 / np.diag(L)), np.linalg.cholesky(A), atol=1e-12)
    # strided views (as the controller passes M[:n, :n]) and out aliasing b
    big = np.zeros((N + 3, N + 3))
    big[:N, :N] = A
    bb = b.copy()
    assert k.cholesky_solve_k(big[:N, :N], bb, np.empty((N + 3, N + 3))[:N, :N], bb)
    np.testing.assert_allclose(A @ bb, b, atol=1e-12)
    bad = A.copy()
    bad[3, 3] = -1.0
    assert not k.cholesky_solve_k(bad, b, L, out)
    bad = A.copy()
    bad[4, 2] = np.nan
    assert not k.cholesky_solve_k(bad, b, L, out)


@pytest.mark.parametrize("modes", [(1,), (3,), (1, 1), (2, 2), (4, 1), (2, 3, 1), (1, 1, 1, 1)])
def test_generated_source_is_valid_python(modes):
    src = k._accelerations_source((modes,))
    compile(src, "<generated>", "exec")
    assert src.count("np.cos(") == len(modes)  # link 1's only under gravity
    # foreshortening blocks (their scratch fits in work for these shapes), under a run-time test
    assert sum(k._fs_size(m) for m in modes) <= (k.WORK_ROWS - 8) * (len(modes) + sum(modes))
    assert src.count("_foreshortening_all(") == 1 and "fore2.shape[0] == 0 and" not in src
    # a shape whose scratch would not fit gets a branch for arms without foreshortening only
    big = ((12,),)
    assert sum(k._fs_size(m) for m in big[0]) > (k.WORK_ROWS - 8) * 13
    src = k._accelerations_source(big)
    assert "_foreshortening_all(" not in src and "fore2.shape[0] == 0 and" in src


@pytest.mark.parametrize("source", [lambda: k._accelerations_source(((2, 2), (3, 3), (2, 3, 1))),
                                    lambda: k._slow_mass_bias_source(((2, 2), (3, 3), (1,)))])
def test_generated_branches_assign_disjoint_locals(source):
    # numba's SSA reconstruction walks the whole function once per variable assigned more than once; names shared
    # by the shapes' branches made every generated local one (~3.5 s of the plant step's first compilation)
    import ast

    fn = ast.parse(source()).body[0]
    branches, node = [], next(s for s in fn.body if isinstance(s, ast.If))
    while isinstance(node, ast.If):
        branches.append(node.body)
        node = node.orelse[0] if node.orelse and isinstance(node.orelse[0], ast.If) else None
    assert len(branches) == 3
    stores = [{n.id for s in body for n in ast.walk(s) if isinstance(n, ast.Name) and isinstance(n.ctx, ast.Store)}
              for body in branches]
    args = {a.arg for a in fn.args.args}
    for i, a in enumerate(stores):
        assert len(a) > 20 and not (a & args)
        for b in stores[i + 1:]:
            assert a & b <= {"ok"}, sorted(a & b)[:10]


@pytest.mark.parametrize("name", list(SPECIALISED_ARMS))
def test_slow_mass_bias_equals_the_reference_for_undeformed_links(name):
    # M(theta, 0), H(theta, dtheta, 0, 0) from the design model's kernel (slow_mass_bias_k's statements): generated
    # for (2, 2) and (3, 3), generic loops otherwise
    arm = SPECIALISED_ARMS[name]()
    a = arm.arrays
    N, n = arm.n_coordinates, arm.n_joints
    rng = np.random.default_rng(5)
    for _ in range(4):
        x, xd = np.zeros(N), np.zeros(N)
        x[:n] = rng.uniform(-np.pi, np.pi, n)
        xd[:n] = rng.normal(size=n)
        M, H = slow_mass_bias(arm, x, xd)
        M_ref, H_ref = ref.mass_bias(arm, x, xd)
        np.testing.assert_allclose(M, M_ref, rtol=0, atol=1e-12 * np.abs(M_ref).max())
        np.testing.assert_allclose(H, H_ref, rtol=0, atol=1e-12 * max(1.0, np.abs(H_ref).max()))
        # and it is the full kernel's value at that state
        M2, H2 = np.empty((N, N)), np.empty(N)
        k.mass_bias_k(x, xd, *a.dynamics_args(), M2, H2, np.empty((k.WORK_ROWS, N)))
        np.testing.assert_allclose(M, M2, rtol=0, atol=1e-13 * np.abs(M2).max())
        np.testing.assert_allclose(H, H2, rtol=0, atol=1e-13 * max(1.0, np.abs(H2).max()))


def test_slow_source_folds_every_modal_coordinate():
    src = k._slow_mass_bias_source()
    body = src.split("if n == 2", 1)[1].split("else:\n        mass_bias_k", 1)[0]
    # the generated branches read angles and joint rates only
    import re
    reads = set(re.findall(r"\bxd?\[(\d+)\]", body))
    assert reads <= {"0", "1", "2"}
    assert "None" not in src
