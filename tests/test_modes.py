"""Clamped-mass mode shapes against textbook roots and beam identities."""

import numpy as np
import pytest

from flexarm.model.modes import clamped_mass_modes, clamped_mass_roots


def test_cantilever_roots():
    np.testing.assert_allclose(clamped_mass_roots(3), [1.87510, 4.69409, 7.85476], atol=5e-6)
    # asymptotic roots (2k - 1) pi / 2 for high modes
    r = clamped_mass_roots(12)
    np.testing.assert_allclose(r[6:], (2 * np.arange(7, 13) - 1) * np.pi / 2, rtol=1e-8)


def test_tip_mass_ratio_one_roots():
    np.testing.assert_allclose(clamped_mass_roots(2, mass_ratio=1.0), [1.24792, 4.03114], atol=5e-6)


def test_roots_satisfy_classical_frequency_equation():
    # classical basis phi = A (cosh - cos) + B (sinh - sin); the two tip rows
    # phi2/b^2 - j x^3 phi1/b = 0 and phi3/b^3 + mu x phi = 0 give a 2x2 determinant
    mu, j = 0.7, 0.05
    for x in clamped_mass_roots(6, mu, j):
        ch, sh, c, s = np.cosh(x), np.sinh(x), np.cos(x), np.sin(x)
        row1 = np.array([ch + c - j * x**3 * (sh + s), sh + s - j * x**3 * (ch - c)])
        row2 = np.array([sh - s + mu * x * (ch - c), ch + c + mu * x * (sh - s)])
        det = row1[0] * row2[1] - row1[1] * row2[0]
        scale = np.linalg.norm(row1) * np.linalg.norm(row2)
        assert abs(det) < 1e-11 * scale


def test_shapes_boundary_conditions_and_normalisation():
    l, rho, EI, M, J = 1.3, 2.0, 7.0, 0.9, 0.03
    modes = clamped_mass_modes(5, l, rho, EI, M, J)
    s0, sl = np.array([0.0]), np.array([l])
    np.testing.assert_allclose(modes.shape(s0)[:, 0], 0, atol=1e-12)
    np.testing.assert_allclose(modes.shape(s0, 1)[:, 0], 0, atol=1e-10)
    np.testing.assert_allclose(modes.shape(sl)[:, 0], 1, atol=1e-12)
    beta4 = (modes.roots / l) ** 4
    # EI phi''(l) = omega^2 J phi'(l) ; EI phi'''(l) = -omega^2 M phi(l), with omega^2 = beta^4 EI / rho
    d2, d1, d3 = modes.shape(sl, 2)[:, 0], modes.shape(sl, 1)[:, 0], modes.shape(sl, 3)[:, 0]
    np.testing.assert_allclose(d2, J * beta4 / rho * d1, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(d3, -M * beta4 / rho * 1.0, rtol=1e-9)
    # beam equation phi'''' = beta^4 phi inside
    s = np.linspace(0.1, l, 7)
    np.testing.assert_allclose(modes.shape(s, 4), beta4[:, None] * modes.shape(s), rtol=1e-8, atol=1e-8)


def test_integrals_accurate_to_1e12():
    # clamped-free identity: ∫ phi^2 = l phi(l)^2 / 4
    modes = clamped_mass_modes(8, 1.7, 1.0, 1.0)
    g = modes.integrals()
    np.testing.assert_allclose(np.diag(g["int_phi_phi"]), 1.7 / 4, rtol=1e-12)
    # orthogonality with the tip mass and inertia, and K = diag(omega^2 m)
    l, rho, EI, M, J = 1.3, 2.0, 7.0, 0.9, 0.03
    modes = clamped_mass_modes(6, l, rho, EI, M, J)
    g = modes.integrals()
    W = rho * g["int_phi_phi"] + M * np.outer(g["tip"], g["tip"]) + J * np.outer(g["tip_slope"], g["tip_slope"])
    K = EI * g["int_dd_dd"]
    mm = modes.modal_masses()
    np.testing.assert_allclose(np.diag(W), mm, rtol=1e-13)
    off = W - np.diag(np.diag(W))
    assert np.abs(off).max() < 1e-12 * mm.max()
    np.testing.assert_allclose(K, np.diag(modes.frequencies**2 * mm), atol=1e-12 * K.max(), rtol=0)
    # ∫ phi ds from the beam equation: ∫ phi'''' = phi'''(l) - phi'''(0) = beta^4 ∫ phi
    beta4 = (modes.roots / l) ** 4
    d3 = modes.shape(np.array([l, 0.0]), 3)
    np.testing.assert_allclose(g["int_phi"], (d3[:, 0] - d3[:, 1]) / beta4, rtol=1e-12)


def test_foreshortening_integrals():
    """G(s) = ∫_0^s phi' phi'^T and its integrals (geometric_nonlinearity), by identities and closed forms."""
    from scipy.integrate import quad
    from flexarm.model.modes import servo_modes

    l = 1.6
    modes = clamped_mass_modes(5, l, 8.0, 3110.0, 5.0, 0.02)
    f = modes.foreshortening_integrals()
    s, w = modes.quadrature()
    G = modes.slope_products(s)
    # G(s) at a node against adaptive quadrature; G(l) = ∫ phi' phi'^T
    for k in (0, 77, s.size - 1):
        for a, b in ((0, 0), (1, 3), (4, 4)):
            ref = quad(lambda t: float(modes.shape(np.array([t]), 1)[a, 0] * modes.shape(np.array([t]), 1)[b, 0]),
                       0.0, s[k], epsabs=1e-13, epsrel=1e-11, limit=200)[0]
            assert abs(G[a, b, k] - ref) <= 1e-12 * abs(f["G_tip"][a, a])
    # the swapped single integrals equal the integrals of G(s), and the contractions are consistent
    np.testing.assert_allclose(f["int_G"], G @ w, rtol=0, atol=1e-13 * np.abs(f["int_G"]).max())
    np.testing.assert_allclose(f["int_s_G"], G @ (w * s), rtol=0, atol=1e-13 * np.abs(f["int_s_G"]).max())
    g22 = (G * G[2, 2][None, None, :]) @ w  # ∫ G_jk G_22 ds
    np.testing.assert_allclose(f["int_G_G"][:, :, 2, 2], g22, rtol=0, atol=1e-13 * np.abs(g22).max())
    gp = np.einsum("kn,jln,n->kjl", modes.shape(s), G, w)
    np.testing.assert_allclose(f["int_phi_G"], gp, rtol=0, atol=1e-13 * np.abs(gp).max())
    # symmetries: G symmetric, ∫ G_jk G_lp symmetric in (jk), (lp) and under the pair swap
    assert np.abs(f["int_phi_G"] - f["int_phi_G"].transpose(0, 2, 1)).max() < 1e-15 * np.abs(f["int_phi_G"]).max()
    g4 = f["int_G_G"]
    for perm in ((1, 0, 2, 3), (0, 1, 3, 2), (2, 3, 0, 1)):
        assert np.abs(g4 - g4.transpose(perm)).max() < 1e-15 * np.abs(g4).max()
    # closed form: the tip-moment shape (s/l)^2 of the servo basis has G(l) = 4 / (3 l) along it
    servo = servo_modes(3, l, 8.0, 3110.0, 5.0, 0.0)
    phi = servo.shape(s)
    c = np.linalg.solve((phi * w) @ phi.T, (phi * w) @ (s / l) ** 2)  # (s/l)^2 = c . phi (in the span)
    assert c @ servo.foreshortening_integrals()["G_tip"] @ c == pytest.approx(4.0 / (3.0 * l), rel=1e-12)
    with pytest.raises(ValueError, match="nodes of quadrature"):
        modes.slope_products(np.array([0.5]))


def test_invalid_inputs():
    with pytest.raises(ValueError, match="count"):
        clamped_mass_roots(0)
    with pytest.raises(ValueError, match="mass_ratio"):
        clamped_mass_roots(2, mass_ratio=-1)
    with pytest.raises(ValueError, match="inertia_ratio"):
        clamped_mass_roots(2, inertia_ratio=np.inf)


def test_servo_modes_are_orthogonal_ritz_vectors_with_a_tip_moment():
    from flexarm.model.modes import RitzModes, servo_modes

    l, rho, EI, M, J = 2.0, 10.0, 5184.0, 10.0, 0.0
    modes = servo_modes(4, l, rho, EI, M, J)
    payload = clamped_mass_modes(3, l, rho, EI, M, J)
    assert isinstance(modes, RitzModes) and modes.count == 4
    g = modes.integrals()
    K = EI * g["int_dd_dd"]
    Mm = rho * g["int_phi_phi"] + M * np.outer(g["tip"], g["tip"]) + J * np.outer(g["tip_slope"], g["tip_slope"])
    np.testing.assert_allclose(K - np.diag(np.diag(K)), 0.0, atol=1e-9 * K.max())
    np.testing.assert_allclose(Mm - np.diag(np.diag(Mm)), 0.0, atol=1e-9 * Mm.max())
    np.testing.assert_allclose(g["tip"], 1.0, rtol=1e-12)
    np.testing.assert_allclose(np.diag(K) / np.diag(Mm), modes.frequencies**2, rtol=1e-10)
    np.testing.assert_allclose(modes.modal_masses(), np.diag(Mm), rtol=1e-12)
    # exact eigenfunctions stay Ritz vectors: the first three are the payload modes
    np.testing.assert_allclose(modes.frequencies[:3], payload.frequencies, rtol=1e-9)
    s = np.linspace(0, l, 9)
    np.testing.assert_allclose(modes.shape(s)[:3], payload.shape(s), atol=1e-8)
    # payload shapes (J = 0) carry no tip moment; the added shape does
    assert np.all(np.abs(payload.shape(np.array([l]), 2)) < 1e-8 * np.abs(payload.shape(np.array([0.0]), 2)))
    assert abs(modes.shape(np.array([l]), 2)[3, 0]) > 0.1 * abs(modes.shape(np.array([0.0]), 2)[3, 0])
    # the Ritz value of the extra shape bounds the 4th eigenvalue from above
    assert modes.frequencies[3] >= clamped_mass_modes(4, l, rho, EI, M, J).frequencies[3]


def test_servo_modes_fall_back_to_clamped_mass_modes():
    from flexarm.model.modes import ClampedMassModes, servo_modes

    one = servo_modes(1, 1.0, 1.0, 1.0, 0.5, 0.0)
    last = servo_modes(3, 1.0, 1.0, 1.0, 0.5, 0.0, tip_moment=False)
    assert isinstance(one, ClampedMassModes) and isinstance(last, ClampedMassModes) and last.count == 3
    with pytest.raises(ValueError, match="count"):
        servo_modes(0, 1.0, 1.0, 1.0)
# ---------------------------------------------------------------------------
# extreme but finite parameters: a valid answer up to the supported ratios, a clear refusal beyond
# ---------------------------------------------------------------------------
def _tip_mass_equation(x, mu):
    """Closed-form frequency equation of a cantilever with a tip mass (J = 0), divided by cosh x."""
    return (1 + np.cos(x) * np.cosh(x) + mu * x * (np.cos(x) * np.sinh(x) - np.sin(x) * np.cosh(x))) / np.cosh(x)


@pytest.mark.parametrize("mu", [1e2, 1e4, 1e6])
def test_heavy_tip_mass_roots_follow_the_closed_form_and_the_static_limit(mu):
    from scipy.optimize import brentq

    roots = clamped_mass_roots(3, mass_ratio=mu)
    # independent roots of the classical equation, bracketed on a fine grid
    xs = np.linspace(1e-4, roots[-1] + 0.5, 400001)
    v = _tip_mass_equation(xs, mu)
    idx = np.flatnonzero(np.sign(v[:-1]) != np.sign(v[1:]))[:3]
    ref = [brentq(_tip_mass_equation, xs[i], xs[i + 1], args=(mu,), xtol=1e-15) for i in idx]
    np.testing.assert_allclose(roots, ref, rtol=1e-11)
    # the tip mass on the static stiffness 3 EI / l^3: x_1^4 = 3 rho l / M (1 + O(1/mu))
    assert abs(roots[0] ** 4 * mu / 3 - 1) < 1.0 / mu


def test_no_root_is_lost_up_to_the_supported_ratios():
    from scipy.optimize import brentq

    from flexarm.model.modes import MAX_RATIO, _boundary_matrices, _frequency_function

    for m_ratio in (0.0, 1.0, 1e3, MAX_RATIO):
        for j_ratio in (0.0, 1.0, 1e3, MAX_RATIO):
            roots = clamped_mass_roots(3, m_ratio, j_ratio)
            # sign changes of the determinant on a grid ~10x finer than the scan (geometric near 0)
            xs = np.concatenate([np.geomspace(1e-4, 0.05, 400), np.linspace(0.05, roots[-1] + 0.1, 4000)])
            v = np.linalg.det(_boundary_matrices(xs, m_ratio, j_ratio))  # = _frequency_function at each (below)
            idx = np.flatnonzero(np.sign(v[:-1]) != np.sign(v[1:]))[:3]
            found = [brentq(_frequency_function, xs[i], xs[i + 1], args=(m_ratio, j_ratio), xtol=1e-15) for i in idx]
            np.testing.assert_allclose(roots, found, rtol=1e-9)


def test_the_scan_s_batched_determinants_are_the_scalar_function_s_bit_for_bit():
    """The root scan evaluates the frequency equation in blocks (one batched determinant); Brent's method refines
    with the scalar function: the two must agree exactly, or a bracket could differ from the scalar scan's."""
    from flexarm.model.modes import _boundary_matrices, _frequency_function

    rng = np.random.default_rng(5)
    xs = np.concatenate([[1e-3], np.sort(rng.uniform(1e-3, 60.0, 300))])
    for m_ratio, j_ratio in ((0.0, 0.0), (0.7, 0.0), (0.0, 0.03), (2.5, 0.4), (1e6, 1e6)):
        batched = np.linalg.det(_boundary_matrices(xs, m_ratio, j_ratio))
        assert np.array_equal(batched, [_frequency_function(x, m_ratio, j_ratio) for x in xs.tolist()])


@pytest.mark.parametrize("kwargs, field", [
    ({"mass_ratio": 1e7}, "mass_ratio"), ({"inertia_ratio": 1e60}, "inertia_ratio"),
    ({"mass_ratio": float("nan")}, "mass_ratio"), ({"mass_ratio": "1"}, "mass_ratio"),
])
def test_unsupported_ratios_are_refused_with_the_range(kwargs, field):
    with pytest.raises(ValueError, match=rf"^{field}( = .* is out of range: must be| must be a real)"):
        clamped_mass_roots(2, **kwargs)


@pytest.mark.parametrize("args", [(1e-60, 1.0, 1.0), (1.0, 1e-60, 1.0), (1.0, 1.0, 1e60), (1e60, 1.0, 1.0)])
def test_absurd_link_parameters_are_refused_not_crashing(args):
    # before: ZeroDivisionError / OverflowError inside the mode computation
    with pytest.raises(ValueError, match=r"(length|density|rigidity) = .* is out of range: must be in \["):
        clamped_mass_modes(2, *args)


def test_extreme_supported_parameters_give_valid_modes():
    # the corners of the physical ranges: finite frequencies, shapes normalised to phi(l) = 1
    for length, density, rigidity, mass in [(1e-3, 1e-6, 1e12, 1e-3), (1e3, 1e5, 1e-6, 0.0), (1e3, 1e-6, 1e-6, 1e3)]:
        m = clamped_mass_modes(2, length, density, rigidity, mass)
        assert np.all(np.isfinite(m.frequencies)) and np.all(m.frequencies > 0)
        np.testing.assert_allclose(m.shape(np.array([length]))[:, 0], 1.0, rtol=1e-8)
