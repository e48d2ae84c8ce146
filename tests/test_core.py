"""Core solvers against closed forms: linear FRF, Duffing H=1, dead zone, Mathieu, baseline."""

import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.optimize
from helpers import finite_difference_jacobian, two_dof_linear

import hypoidjax as hj


def test_fourier_layout_and_derivative():
    s = hj.FourierSeries.from_harmonics(1.0, [0.2, 0.0], [0.3, -0.1])
    assert np.allclose(s.coeffs, [1.0, 0.2, 0.3, 0.0, -0.1])
    phi = np.linspace(0, 2 * np.pi, 7)
    expect = 1 + 0.2 * np.cos(phi) + 0.3 * np.sin(phi) - 0.1 * np.sin(2 * phi)
    assert np.allclose(s(phi), expect)
    d2 = -0.2 * np.cos(phi) - 0.3 * np.sin(phi) + 0.4 * np.sin(2 * phi)
    assert np.allclose(s(phi, derivative=2), d2)
    fit = hj.fit_samples(s(np.arange(16) * 2 * np.pi / 16), 2)
    assert np.allclose(fit.coeffs, s.coeffs)


def test_dft_roundtrip_is_exact_on_r_harmonics():
    hb = hj.HarmonicBalance(5, 32)
    c = np.random.default_rng(0).normal(size=(hb.ncoeff, 2))
    assert np.allclose(hb.analysis() @ (hb.synthesis() @ c), c)


@pytest.fixture(scope="module")
def linear_branch():
    sys = two_dof_linear()
    return sys, hj.continuation(sys, 0.2, 2.5, harmonics=3, max_step=0.05)


def test_linear_two_dof_against_analytic_frf(linear_branch):
    sys, b = linear_branch
    assert b.result == hj.RESULTS.successful
    d = b.to_numpy()
    assert len(d["omega"]) > 30
    for w, c in zip(d["omega"], d["coeffs"]):
        z = np.asarray(sys.receptance(w))
        assert np.allclose(c[1], z.real, atol=1e-9)
        assert np.allclose(c[2], -z.imag, atol=1e-9)
        assert np.allclose(c[0], np.linalg.solve(np.asarray(sys.K), [0.2, 0.0]), atol=1e-10)
        assert np.allclose(c[3:], 0.0, atol=1e-9)


def test_linear_floquet_multipliers_are_exp_of_eigenvalues(linear_branch):
    sys, b = linear_branch
    i = 10
    w = float(b.omega[i])
    m, c, k = (np.asarray(a) for a in (sys.M, sys.C, sys.K))
    a = np.block([[np.zeros((2, 2)), np.eye(2)], [-np.linalg.solve(m, k), -np.linalg.solve(m, c)]])
    expect = np.exp(np.linalg.eigvals(a) * 2 * np.pi / w)
    got = np.asarray(b.multipliers[i])
    assert np.allclose(np.sort(np.abs(got)), np.sort(np.abs(expect)), rtol=1e-8)
    assert bool(b.stable[: len(b)].all())


DUFFING_PEAK = (1.266634, 2.841625)


def _amplitude(sol):
    c = np.asarray(sol.coeffs)[:, 0]
    return float(np.hypot(c[1], c[2]))


def test_duffing_single_harmonic_closed_form():
    duff = hj.Duffing()
    hb = hj.HarmonicBalance(1, 16)
    for w, amp in [DUFFING_PEAK, (1.116301, 1.0), (0.949406, 1.0)]:
        # Start from the closed-form phase, x = A cos(Ωt - φ), tan φ = cΩ/(κ - μΩ² + 3γA²/4),
        # so Newton lands on the intended one of the coexisting solutions.
        phi = np.arctan2(0.05 * w, 1 - w**2 + 0.75 * 0.1 * amp**2)
        guess = jnp.asarray([[0.0], [amp * np.cos(phi) * 1.01], [amp * np.sin(phi)]])
        sol = hj.solve_hbm(duff, w, hb, guess)
        assert sol.converged
        # The stated Ω are rounded to 1e-6; dA/dΩ there is ~10, so agree to ~1e-5.
        assert abs(_amplitude(sol) - amp) < 3e-5


def test_duffing_continuation_reaches_the_closed_form_peak_and_fold():
    b = hj.continuation(hj.Duffing(), 0.5, 2.0, harmonics=1, samples=16, max_step=0.05)
    d = b.to_numpy()
    amp = np.hypot(d["coeffs"][:, 1, 0], d["coeffs"][:, 2, 0])
    i = int(np.argmax(amp))
    assert abs(amp[i] - DUFFING_PEAK[1]) < 5e-3
    assert abs(d["omega"][i] - DUFFING_PEAK[0]) < 5e-3
    # Hardening: a fold beyond the peak and an unstable middle branch between the folds.
    tp = b.turning_points()
    assert len(tp) == 2 and tp[0] > DUFFING_PEAK[0] > tp[1]
    assert (~d["stable"]).any()
    assert set(d["label"][d["label"] != ""]) == {"fold"}


@pytest.mark.parametrize("amp, k_eq", [(2.0, 0.391002), (3.0, 0.583583)])
def test_dead_zone_describing_function(amp, k_eq):
    hb = hj.HarmonicBalance(1, 8192)
    x = amp * np.cos(hb.sample_phases())
    first = np.asarray(hb.analysis() @ hj.backlash(jnp.asarray(x)))
    assert abs(first[1] / amp - k_eq) < 2e-6
    # Closed form, b = 1.
    a = 1.0 / amp
    assert abs(1 - 2 / np.pi * (np.arcsin(a) + a * np.sqrt(1 - a * a)) - k_eq) < 1e-6


@pytest.fixture(scope="module")
def mathieu_trace():
    hb = hj.HarmonicBalance(1, 8)
    zeros = jnp.zeros((3, 1))

    @jax.jit
    def trace(delta):
        mono = hj.monodromy(hj.Mathieu(delta, 0.1), hb, zeros, 1.0, 512)
        return jnp.trace(mono)

    return lambda d: float(trace(jnp.asarray(d)))


@pytest.mark.parametrize(
    "expect, bracket, sign",
    [
        (-0.004978, (-0.02, 0.05), 2.0),
        (0.198781, (0.15, 0.25), -2.0),
        (0.298719, (0.25, 0.35), -2.0),
        (0.999167, (0.99, 1.0016), 2.0),
        (1.004145, (1.0016, 1.01), 2.0),
    ],
)
def test_mathieu_transition_curves(mathieu_trace, expect, bracket, sign):
    delta = scipy.optimize.brentq(lambda d: mathieu_trace(d) - sign, *bracket, xtol=1e-12)
    assert abs(delta - expect) < 2e-6


def test_floquet_on_the_mathieu_tongue_is_unstable():
    hb = hj.HarmonicBalance(1, 8)
    inside = hj.floquet(hj.Mathieu(0.25, 0.1), hb, jnp.zeros((3, 1)), 1.0)
    outside = hj.floquet(hj.Mathieu(0.5, 0.1), hb, jnp.zeros((3, 1)), 1.0)
    assert not bool(inside.stable) and float(inside.multipliers[0].real) < -1
    assert bool(outside.stable)  # undamped: on the unit circle
    assert np.allclose(np.abs(outside.multipliers), 1.0, atol=1e-8)


@pytest.fixture(scope="module")
def baseline_branch():
    return hj.continuation(hj.preset("ch3-baseline"), 0.2, 2.5, harmonics=16)


def test_baseline_branch_structure(baseline_branch_r8):
    # R = 8 (the session's shared branch): the R = 16 program is compiled only by slow tests.
    b = baseline_branch_r8
    assert b.result == hj.RESULTS.successful
    d = b.to_numpy()
    assert d["omega"][0] == pytest.approx(0.2) and d["omega"][-1] >= 2.5
    # Linear at low Ω: in contact, the mean is the static deflection 1 + T̃p(1+η).
    assert d["mean"][0] == pytest.approx(1 + 0.1 * 1.75, abs=2e-3)
    assert d["xmin"][0] > 1
    # Softening (single-sided impact) then hardening (double-sided): four folds.
    tp = b.turning_points()
    assert len(tp) == 4
    assert tp[0] > tp[1] < tp[2] > tp[3]
    i = int(np.argmax(d["rms"]))
    assert d["xmin"][i] < -1 < 1 < d["xmax"][i]  # double-sided impact at the peak
    # Stability changes are labelled; the folds are labelled as folds.
    labels = [lab for _, lab, _ in b.bifurcations()]
    assert labels.count("fold") >= 4 and "period-doubling" in labels
    # Every accepted point really solves the harmonic balance.
    hb = b.hb
    res = jax.vmap(lambda c, w: jnp.max(jnp.abs(hb.residual(hj.preset("ch3-baseline"), c, w))))(
        b.coeffs[: len(b)], b.omega[: len(b)]
    )
    assert float(jnp.max(res)) < 1e-8


TEXT_FOLDS = [0.8064, 0.7116]  # section 3.4.1: single-sided, then double-sided impact
TEXT_PEAK = 0.8439


def test_text_turning_points_belong_to_the_half_load_case(baseline_branch):
    """Section 3.4.1's Fig 3.3 numbers do not fit Table 3.1 (T̃p = 0.1) but do fit T̃p = 0.5.

    With T̃p = 0.1 contact is lost where the linear response ẽ3 Ω²/|1 - Ω² + 2iζ(1+η)Ω|
    reaches the static deflection 0.175, near Ω = 0.52, far below the text's 0.8064. The
    same continuation for `ch4-load-0.5` lands within 1 % of all three stated numbers.
    """
    tp = baseline_branch.turning_points()
    assert abs(tp[2] - TEXT_PEAK) / TEXT_PEAK < 0.01  # the peak is robust
    assert abs(tp[0] - TEXT_FOLDS[0]) > 0.2 and abs(tp[1] - TEXT_FOLDS[1]) > 0.2
    half = hj.continuation(hj.preset("ch4-load-0.5"), 0.2, 2.5, harmonics=16)
    tp5 = half.turning_points()
    assert len(tp5) == 4
    assert np.allclose(tp5[:2], TEXT_FOLDS, rtol=0.01)
    d = half.to_numpy()
    assert abs(d["omega"][np.argmax(d["rms"])] - TEXT_PEAK) / TEXT_PEAK < 0.01


def test_autodiff_jacobian_matches_finite_differences(baseline_branch):
    p = hj.preset("ch3-baseline")
    b = baseline_branch
    i = int(np.argmax(np.asarray(b.rms[: len(b)])))
    hb, c, w = b.hb, b.coeffs[i], b.omega[i]
    fn = lambda x: hb.residual(p, x, w)
    jac = np.asarray(jax.jacfwd(fn)(c)).reshape(hb.ncoeff, hb.ncoeff)
    fd = finite_difference_jacobian(fn, np.asarray(c)).reshape(hb.ncoeff, hb.ncoeff)
    assert np.allclose(jac, fd, atol=1e-6 * np.max(np.abs(jac)))
    dw = jax.grad(lambda om: hb.residual(p, c, om)[1, 0])(w)
    fdw = (hb.residual(p, c, w + 1e-6)[1, 0] - hb.residual(p, c, w - 1e-6)[1, 0]) / 2e-6
    assert abs(float(dw) - float(fdw)) < 1e-5 * max(1.0, abs(float(dw)))


def test_harmonic_count_convergence(baseline_branch):
    b8 = hj.continuation(hj.preset("ch3-baseline"), 0.2, 2.5, harmonics=8, stability=False)
    b32 = hj.continuation(hj.preset("ch3-baseline"), 0.3, 1.0, harmonics=32, stability=False)
    peaks = [float(np.max(np.asarray(b.rms[: len(b)]))) for b in (b8, baseline_branch, b32)]
    tps = [np.array(b.turning_points()[:4]) for b in (b8, baseline_branch, b32)]
    assert abs(peaks[1] - peaks[2]) < abs(peaks[0] - peaks[2]) + 1e-4
    assert abs(peaks[1] - peaks[2]) / peaks[2] < 2e-3
    assert np.max(np.abs(tps[1] - tps[2])) < 5e-3


def test_physical_conversion_table_3_2():
    p = hj.preset("table-3.2")
    s = p.scales
    assert float(s.omega_n) == pytest.approx(4635.3, abs=0.1)  # the text states 4893
    assert float(p.eta) == pytest.approx(6.946, abs=1e-3)  # Table 3.1 uses 0.75
    assert float(p.zeta) == pytest.approx(0.03)
    # With the text's ωn, Ω in [0.2, 2.5] is 155.7-1946.8 Hz (the text: 154-1947 Hz).
    text = hj.DimensionalScales(4893.0, 20e-6)
    assert float(text.omega_to_hz(2.5)) == pytest.approx(1946.8, abs=0.1)
    assert float(s.x_to_um(10.0)) == pytest.approx(200.0)
    assert float(s.hz_to_omega(s.omega_to_hz(0.7))) == pytest.approx(0.7)


def test_from_physical_round_trip():
    ip, ig, lp, lg, k, b = 0.03, 0.08, 0.026, 0.1119, 1.2e8, 20e-6
    p = hj.TorsionalGearPair.from_physical(Ip=ip, Ig=ig, lam_pd=lp, lam_gd=lg, k_d=k, c_d=300.0, Tp=5.0, backlash=b)
    me = 1 / (lp**2 / ip + lg**2 / ig)
    wn = np.sqrt(k / me)
    assert float(p.scales.omega_n) == pytest.approx(wn)
    # The dimensionless static deflection matches the physical one: x = F/k with the mesh force
    # F = me (λp Tp/Ip + λg Tg/Ig).
    tg = lg / lp * 5.0
    x_phys = me * (lp * 5.0 / ip + lg * tg / ig) / k
    assert float(p.reference_state()[0]) - 1 == pytest.approx(x_phys / b, rel=1e-10)


def test_structured_jacobian_equals_autodiff_of_residual(baseline_branch):
    p = hj.preset("ch3-baseline")
    b = baseline_branch
    hb = b.hb
    for i in (5, int(np.argmax(np.asarray(b.rms[: len(b)]))), len(b) - 3):
        c, w = b.coeffs[i], b.omega[i]
        jx, jw = hb.jacobian(p, c, w)
        ref = jax.jacfwd(lambda x: hb.residual(p, x, w).ravel())(c).reshape(jx.shape)
        refw = jax.jacfwd(lambda om: hb.residual(p, c, om).ravel())(w)
        assert np.allclose(jx, ref, atol=1e-10 * float(jnp.max(jnp.abs(ref))))
        assert np.allclose(jw, refw, atol=1e-10 * float(jnp.max(jnp.abs(refw))))
    # and on a 2-DOF system
    sys2 = two_dof_linear()
    hb2 = hj.HarmonicBalance(3, 16)
    c2 = jnp.asarray(np.random.default_rng(1).normal(size=(7, 2)))
    jx, _ = hb2.jacobian(sys2, c2, 0.7)
    ref = jax.jacfwd(lambda x: hb2.residual(sys2, x, 0.7).ravel())(c2).reshape(jx.shape)
    assert np.allclose(jx, ref, atol=1e-12)


@pytest.mark.parametrize("r, n, k", [(16, 256, 1), (3, 7, 2), (4, 9, 3), (5, 12, 1), (2, 64, 4)])
def test_aft_jacobian_from_dfts_equals_the_dense_products(r, n, k):
    """The AFT Jacobian's force terms from the samples' DFTs equal ``P diag(A) E + P diag(B) E D``
    formed densely, also with so few samples that harmonics up to 2R alias (n < 4R)."""
    from hypoidjax._fourier import derivative_matrix
    from hypoidjax._solvers.hbm import _aft_jacobian

    hb = hj.HarmonicBalance(r, n)
    p, e = np.asarray(hb.analysis()), np.asarray(hb.synthesis())
    rng = np.random.default_rng(r * n + k)
    a, b = rng.normal(size=(n, k, k)), rng.normal(size=(n, k, k))
    ref = np.einsum("rt,tij,ts->risj", p, a, e) + np.einsum("rt,tij,ts->risj", p, b, e @ derivative_matrix(r))
    got = np.asarray(_aft_jacobian(r, n, jnp.asarray(a), jnp.asarray(b)))
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-13 * np.abs(ref).max())


def test_expm_batch_matches_scipy_pade():
    from hypoidjax._solvers.floquet import expm_batch

    a = (
        jnp.asarray(np.random.default_rng(2).normal(size=(6, 4, 4)))
        * jnp.asarray([0.01, 0.1, 1, 3, 10, 30])[:, None, None]
    )
    ref = jax.vmap(jax.scipy.linalg.expm)(a)
    for k in range(6):
        got = expm_batch(a[k : k + 1])[0]
        assert np.allclose(got, ref[k], rtol=1e-11, atol=1e-12 * float(jnp.max(jnp.abs(ref[k]))))


def _state_at_zero(c, w):
    r = (c.shape[0] - 1) // 2
    return jnp.asarray([c[0, 0] + c[1::2, 0].sum(), w * (np.arange(1, r + 1) * c[2::2, 0]).sum()])


def test_floquet_with_switch_splitting_matches_the_exact_flow_map(baseline_branch):
    """Impacts make the variational equation jump; splitting at the crossings (and saltation
    where the field jumps) must reproduce finite differences of the exact period map."""
    import equinox as eqx

    from hypoidjax.presets import baseline_pair

    p = hj.preset("ch3-baseline")
    b = baseline_branch
    d = b.to_numpy()
    for i in (int(np.argmax(d["rms"])), 100):
        c, w = d["coeffs"][i], float(d["omega"][i])
        mono = np.asarray(hj.flow_monodromy(p, _state_at_zero(c, w), w))
        ref = np.max(np.abs(np.linalg.eigvals(mono)))
        got = float(np.max(np.abs(d["multipliers"][i])))
        assert abs(got - ref) < 3e-3 * ref  # R = 16 truncation of the orbit dominates
    # Asymmetric radii: the force jumps at x̃ = -1 and 0 (blended for Newton, sharp for Floquet).
    asym = eqx.tree_at(lambda q: q.switch_width, baseline_pair(rp=1.15, rg=1.15), jnp.asarray(0.01))
    hb = hj.HarmonicBalance(16)
    guess = b.coeffs[int(np.argmax(d["rms"]))]
    sol = hj.solve_hbm(asym, 0.86, hb, guess)
    assert sol.converged
    assert float(hj.signal_statistics(hb, sol.coeffs)[3]) < -1  # double-sided impact: crosses both switches
    got = float(jnp.max(jnp.abs(hj.floquet(asym, hb, sol.coeffs, 0.86).multipliers)))
    sharp = asym.variational_model()
    ref = np.max(
        np.abs(
            np.linalg.eigvals(np.asarray(hj.flow_monodromy(sharp, _state_at_zero(np.asarray(sol.coeffs), 0.86), 0.86)))
        )
    )
    assert abs(got - ref) < 1e-2 * ref


class _Grazing(hj.AbstractSystem):
    """1 DOF, linear, with a switch ``q - c`` that the solution ``cos(w (t - t*))`` crosses twice
    inside one Floquet grid step (``t* ± 0.3 h`` around the middle of step 0)."""

    c: float

    @property
    def ndof(self):
        return 1

    def mass_matrix(self):
        return jnp.eye(1)

    def force(self, t, q, v, omega):
        return -q - 0.1 * v

    def switch_functions(self, t, q, omega):
        return jnp.stack([q[0] - self.c])

    def jacobian_piecewise_constant(self):
        return True


# Six Newton steps from the chord of a sub-step much wider than the contact (0.3, 0.12): 2e-12.
@pytest.mark.parametrize("peak, half, atol", [(0.5, 0.3, 1e-12), (0.3, 0.12, 1e-11)])
def test_a_switch_grazing_inside_one_grid_step_is_found_twice(peak, half, atol):
    """The extremum node of `_all_switch_crossings`: a contact entered and left between two
    grid nodes (the values at both ends agree in sign) still gives both crossings, to Newton
    precision, and the monodromy of this linear system is then the exact ``exp(A T)``. The
    contact lies in ``(peak ± half) h`` of step 0: with (0.3, 0.12) it is over before the
    step's middle, so only the switch's value at the extremum node shows it."""
    import scipy.linalg

    from hypoidjax._solvers.floquet import _all_switch_crossings

    n, w = 16, 1.0
    h = 2 * np.pi / w / n
    t_star = peak * h  # the solution's maximum, inside step 0
    sys = _Grazing(float(np.cos(half * h * w)))
    hb = hj.HarmonicBalance(1)
    coeffs = jnp.asarray([[0.0], [np.cos(w * t_star)], [np.sin(w * t_star)]])
    tc, k, valid, _, overflow = _all_switch_crossings(sys, hb, coeffs, w, n)
    assert int(jnp.sum(valid)) == 2 and not bool(overflow)
    np.testing.assert_allclose(np.asarray(tc[:2]), [t_star - half * h, t_star + half * h], rtol=0, atol=atol)
    assert np.all(np.asarray(k[:2]) == 0)
    # The field is smooth across this switch (a marker only): saltation is the identity.
    a = np.array([[0.0, 1.0], [-1.0, -0.1]])
    mono = hj.monodromy(sys, hb, coeffs, w, n)
    np.testing.assert_allclose(np.asarray(mono), scipy.linalg.expm(a * 2 * np.pi / w), rtol=0, atol=1e-13)


class _Jumping(_Grazing):
    """`_Grazing` with extra damping `d` where ``q > c``: the vector field jumps at both crossings."""

    d: float
    piecewise_constant: bool

    def force(self, t, q, v, omega):
        return -q - 0.1 * v - self.d * v * (q[0] > self.c)

    def jacobian_piecewise_constant(self):
        return self.piecewise_constant


class _JumpingTwice(_Jumping):
    """`_Jumping` declaring its switch twice: two switch functions that vanish together."""

    def switch_functions(self, t, q, omega):
        return jnp.stack([q[0] - self.c, q[0] - self.c])


def _two_jumps(piecewise_constant, declared_twice, n=16, w=1.0, d=0.5):
    """`_Jumping` (or `_JumpingTwice`) with a solution ``cos(w (t - t*))`` that enters and
    leaves ``q > c`` inside grid step 0, and its exact monodromy
    ``exp(A₀(T - t₂)) S₂ exp(A₁(t₂ - t₁)) S₁ exp(A₀ t₁)`` with ``S = I ∓ d e₂e₁ᵀ``
    (``Δf = ∓ d v e₂`` over ``∇g·f = v``). Returns ``(system, coeffs, exact, exp(A₀ T))``."""
    import scipy.linalg

    h = 2 * np.pi / w / n
    t_star = 0.5 * h
    sys = (_JumpingTwice if declared_twice else _Jumping)(float(np.cos(0.3 * h * w)), d, piecewise_constant)
    coeffs = jnp.asarray([[0.0], [np.cos(w * t_star)], [np.sin(w * t_star)]])
    t1, t2, period = t_star - 0.3 * h, t_star + 0.3 * h, 2 * np.pi / w
    a0 = np.array([[0.0, 1.0], [-1.0, -0.1]])
    a1 = a0 - np.array([[0.0, 0.0], [0.0, d]])
    enter, leave = np.array([[1.0, 0.0], [-d, 1.0]]), np.array([[1.0, 0.0], [d, 1.0]])
    exact = (
        scipy.linalg.expm(a0 * (period - t2)) @ leave @ scipy.linalg.expm(a1 * (t2 - t1)) @ enter
    ) @ scipy.linalg.expm(a0 * t1)
    return sys, coeffs, exact, scipy.linalg.expm(a0 * period)


@pytest.mark.parametrize("declared_twice", [False, True])
@pytest.mark.parametrize("piecewise_constant", [True, False])
def test_two_jumps_inside_one_grid_step_get_their_saltations(piecewise_constant, declared_twice):
    """Both crossings of one grid step, each with its saltation (`_two_jumps`), on the exact
    path and on the stepped Magnus path (the Jacobian is constant between the switches, so the
    Magnus steps are exact). A switch declared twice (both vanish at the same instants) is
    one surface: one saltation per crossing."""
    sys, coeffs, exact, _ = _two_jumps(piecewise_constant, declared_twice)
    mono = np.asarray(hj.monodromy(sys, hj.HarmonicBalance(1), coeffs, 1.0, 16))
    np.testing.assert_allclose(mono, exact, rtol=0, atol=1e-12)


@pytest.mark.parametrize("n_other", [0, 3, 8, 9, 20])
def test_interval_weights_are_those_of_each_interval(n_other):
    """The exponential-collocation weights of a period cut at crossings: the half-steps share
    one set, the padding (width 0) is the identity, and every other interval gets its own, also
    past the first chunk of 8 (computing one chunk only would fail at 9 and 20)."""
    from hypoidjax._solvers.floquet import _interval_weights, _stage_weights

    rng = np.random.default_rng(n_other)
    lam = jnp.asarray(rng.normal(-0.3, 1.0, 6) + 1j * rng.normal(0.0, 20.0, 6))
    n, half = 48, 0.05
    width = np.full(n, half)
    kinds = rng.permutation(n)
    width[kinds[:n_other]] = rng.uniform(0.0, half, n_other)  # cut by a crossing
    width[kinds[n_other : n_other + 5]] = 0.0  # padding at T
    standard = width == half
    got = jax.jit(lambda w, s: _interval_weights(lam, w, s, half, 24))(jnp.asarray(width), jnp.asarray(standard))
    want = _stage_weights(jnp.asarray(width)[:, None] * lam[None])
    for g, w in zip(jax.tree.leaves(got), jax.tree.leaves(want)):
        np.testing.assert_allclose(g, w, rtol=1e-13, atol=1e-15)


def test_rank_orderings_equal_numpy_stable_sorts():
    """The crossing search's sort-free orderings: ties keep their order, NaN goes last; the
    merge puts an entry of the first list before an equal one of the second."""
    from hypoidjax._solvers.floquet import _argsort_small, _merge_sorted

    rng = np.random.default_rng(7)
    argsort = jax.jit(_argsort_small)
    for n in (1, 2, 7, 64):
        for trial in range(6):
            x = rng.integers(0, 4, n).astype(float) if trial % 2 else rng.normal(size=n)
            if trial == 2:
                x[rng.integers(0, n, max(1, n // 3))] = np.nan
            if trial == 4:
                x[rng.integers(0, n, max(1, n // 3))] = np.inf
            np.testing.assert_array_equal(argsort(jnp.asarray(x)), np.argsort(x, kind="stable"))
    merge = jax.jit(_merge_sorted)
    for _ in range(5):
        a = np.sort(rng.integers(0, 12, 17)).astype(float)
        b = np.sort(rng.integers(0, 12, 6)).astype(float)
        merged, from_a, at_b = merge(jnp.asarray(a), jnp.asarray(b))
        order = np.argsort(np.concatenate([a, b]), kind="stable")
        np.testing.assert_array_equal(merged, np.concatenate([a, b])[order])
        np.testing.assert_array_equal(from_a, order < a.size)
        np.testing.assert_array_equal(at_b, np.argsort(order)[a.size :])


@pytest.mark.parametrize("stages", [2, 3])
def test_stage_weights_are_the_collocation_integrals(stages):
    """``a_ij = ∫₀^{c_i} e^{z(c_i-σ)} ℓ_j(σ) dσ`` and ``b_j`` (the same to 1) against a 64-point
    Gauss-Legendre quadrature, for ``z`` on both sides of the series' switch at ``|z| = 1``,
    strongly damped and fast-oscillating; the nodes are the Gauss nodes and the ``ℓ_j`` their
    Lagrange polynomials (``ℓ_j(c_i) = δ_ij``)."""
    from hypoidjax._solvers.floquet import _gauss_nodes, _lagrange_coefficients, _stage_weights

    z = np.array([1e-9, 0.3 + 0.2j, -0.7j, 0.999, -1.001, 2.5 + 3j, -25.0 + 5j, 30j, -1e-3 + 15j])
    nodes = _gauss_nodes(stages)
    p = _lagrange_coefficients(nodes)
    ell = [[np.polynomial.polynomial.polyval(c, p[j]) for j in range(stages)] for c in nodes]
    np.testing.assert_allclose(ell, np.eye(stages), atol=1e-13)
    x, w = np.polynomial.legendre.leggauss(64)

    def integral(c, j):
        sig = 0.5 * c * (x + 1)
        ell = np.polynomial.polynomial.polyval(sig, p[j])
        return 0.5 * c * np.sum(w * np.exp(z[:, None] * (c - sig)) * ell, axis=1)

    e, ec, a, b = _stage_weights(jnp.asarray(z), stages)
    np.testing.assert_allclose(e, np.exp(z), rtol=1e-15)
    for i, c in enumerate(nodes):
        np.testing.assert_allclose(ec[i], np.exp(c * z), rtol=1e-15)
        for j in range(stages):
            np.testing.assert_allclose(a[i][j], integral(c, j), rtol=1e-13, atol=1e-15)
    for j in range(stages):
        np.testing.assert_allclose(b[j], integral(1.0, j), rtol=1e-13, atol=1e-15)


@pytest.mark.parametrize("declared_twice", [False, True])
def test_branch_multipliers_of_a_jumping_period_are_those_of_its_monodromy(declared_twice):
    """`branch_multipliers` propagates a period with crossings from its first crossing round to
    it again (one exponential fewer: a matrix similar to the monodromy): with the two jumps of
    `_two_jumps`, each saltation must still follow its own crossing for the eigenvalues of the
    exact product to come out. A period without a crossing (a second row, ``cos`` kept below
    the switch) is ``exp(A₀ T)``."""
    from hypoidjax._solvers.floquet import branch_multipliers

    sys, crossing, exact, free = _two_jumps(True, declared_twice)
    coeffs = jnp.stack([crossing, jnp.asarray([[0.0], [0.5], [0.0]])])
    mu = np.asarray(branch_multipliers(sys, hj.HarmonicBalance(1), lambda k: coeffs[k], jnp.ones(2), 2, 16))
    for got, ref in zip(mu, (exact, free)):
        np.testing.assert_allclose(np.sort_complex(got), np.sort_complex(np.linalg.eigvals(ref)), rtol=0, atol=1e-12)


@pytest.mark.parametrize("piecewise_constant", [True, False])
def test_more_crossings_than_the_cap_are_reported_unresolved(piecewise_constant):
    """A solution ``cos 5ωt`` crosses the switch ``q = 0`` ten times a period: more than the
    8 that 8 steps resolve (on the exact path at most `n_steps`, on the stepped ones at most
    ``max(8, n_steps / 2)``), so the monodromy is NaN and `floquet` says it is unresolved
    (stable False by default, not by analysis); 32 steps resolve it, and the linear field's
    monodromy is then ``exp(A T)``."""
    import scipy.linalg

    sys, w = _Jumping(0.0, 0.0, piecewise_constant), 1.0
    hb = hj.HarmonicBalance(5)
    coeffs = jnp.zeros((11, 1)).at[9, 0].set(1.0)  # cos 5ωt
    t, q, _, _ = hb.states(coeffs, w)
    np.testing.assert_allclose(np.asarray(q[:, 0]), np.cos(5 * w * np.asarray(t)), atol=1e-14)
    coarse = hj.floquet(sys, hb, coeffs, w, n_steps=8)
    assert not bool(coarse.resolved) and not bool(coarse.stable)
    assert np.all(np.isnan(np.asarray(coarse.multipliers)))
    fine = hj.floquet(sys, hb, coeffs, w, n_steps=32)
    assert bool(fine.resolved) and bool(fine.stable)
    a = np.array([[0.0, 1.0], [-1.0, -0.1]])
    np.testing.assert_allclose(np.asarray(fine.monodromy), scipy.linalg.expm(a * 2 * np.pi / w), rtol=0, atol=1e-12)


def test_a_branch_lists_its_unresolved_points(baseline_branch_r8):
    """`floquet_unresolved`: the points with NaN multipliers, none when stability was off."""
    b = baseline_branch_r8
    assert b.floquet_unresolved().size == 0
    broken = eqx.tree_at(lambda x: x.multipliers, b, b.multipliers.at[3].set(jnp.nan))
    assert list(broken.floquet_unresolved()) == [3]
    off = eqx.tree_at(lambda x: x.multipliers, b, jnp.full_like(b.multipliers, jnp.nan))
    assert dataclasses.replace(off, stability=False).floquet_unresolved().size == 0


def test_the_rigid_mode_complement_is_an_orthonormal_basis_of_the_rest():
    """`system_multipliers` projects on ``span(U)⊥`` by Householder reflections: orthonormal,
    orthogonal to U, also for columns with a zero first entry."""
    from hypoidjax._solvers.floquet import _complement

    rng = np.random.default_rng(1)
    coordinate = np.zeros((6, 2))
    coordinate[1, 0], coordinate[3, 1] = 1.0, -2.0
    for u in (rng.standard_normal((28, 2)), rng.standard_normal((7, 3)), coordinate):
        q = np.asarray(_complement(jnp.asarray(u)))
        m, j = u.shape
        assert q.shape == (m, m - j)
        np.testing.assert_allclose(q.T @ q, np.eye(m - j), rtol=0, atol=1e-14)
        np.testing.assert_allclose(q.T @ u, 0.0, rtol=0, atol=1e-14)


def test_gauss_states_from_the_grid_equal_the_trigonometric_basis(baseline_branch):
    """The dense Magnus path takes the Gauss points of grid half-steps from a constant basis
    and evaluates the trigonometric basis only on intervals cut at a crossing: at an impacting
    point (8 crossings) every interval's state must equal the direct evaluation."""
    from hypoidjax._solvers import floquet as F

    p = hj.preset("ch3-baseline").variational_model()
    b = baseline_branch
    d = b.to_numpy()
    i = int(np.argmax(d["rms"]))
    c, w, hb, n_steps = jnp.asarray(d["coeffs"][i]), jnp.asarray(d["omega"][i]), b.hb, 64
    crossings = F._all_switch_crossings(p, hb, c, w, n_steps)
    assert int(jnp.sum(crossings[2])) >= 4
    start, width, standard, _ = F._switch_intervals(p, hb, c, w, n_steps, crossings)
    assert 0 < int(jnp.sum(~standard & (width > 0))) < standard.shape[0]
    t = start[:, None] + width[:, None] * jnp.asarray(F._GAUSS)[None, :]
    q, v = F._gauss_states(hb, c, w, t, 2 * n_steps, standard)
    q_ref, v_ref = F._state(hb, c, w, t.ravel())
    cut = np.repeat(np.asarray(width > 0), 2)  # zero-width padding: its state is never used
    assert np.allclose(np.asarray(q)[cut], np.asarray(q_ref)[cut], rtol=0, atol=1e-12)
    assert np.allclose(np.asarray(v)[cut], np.asarray(v_ref)[cut], rtol=0, atol=1e-11)
