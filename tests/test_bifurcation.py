"""Located bifurcations against closed forms, an independent Newton on the defining systems,
the Mathieu transition curves and shooting on the exact flow map."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.optimize

import hypoidjax as hj
from hypoidjax._solvers.bifurcation import fold_system, period_doubling_system


# ----------------------------------------------------------------------------- Duffing, H = 1
DUFF = dict(mu=1.0, c=0.05, kappa=1.0, gamma=0.1, P=0.18)


def _amplitude_equation(a2, w):
    """``G(A², Ω)`` of the one-harmonic Duffing balance; zero on the solution curve."""
    m, c, k, g, p = (DUFF[n] for n in ("mu", "c", "kappa", "gamma", "P"))
    return a2 * ((k - m * w**2 + 0.75 * g * a2) ** 2 + (c * w) ** 2) - p**2


def _closed_form_folds():
    """Folds of the amplitude curve: ``G = 0`` and ``∂G/∂(A²) = 0``, by scipy."""
    m, c, k, g = (DUFF[n] for n in ("mu", "c", "kappa", "gamma"))

    def dg(a2, w):  # ∂G/∂(A²)
        s = k - m * w**2 + 0.75 * g * a2
        return s**2 + (c * w) ** 2 + 1.5 * g * a2 * s

    out = []
    for guess in ((8.0, 1.27), (1.0, 1.12)):
        a2, w = scipy.optimize.fsolve(lambda z: [_amplitude_equation(*z), dg(*z)], guess, xtol=1e-13)
        out.append(w)
    return sorted(out)


def _closed_form_peak():
    """Largest amplitude: ``∂G/∂Ω = 0`` on ``G = 0``, i.e. ``κ - μΩ² + 3γA²/4 = c²/(2μ)`` and
    ``A² ((c²/2μ)² + c²Ω²) = P²``."""
    m, c, k, g, p = (DUFF[n] for n in ("mu", "c", "kappa", "gamma", "P"))
    d = c * c / (2 * m)
    amp = lambda w: p / np.sqrt(d * d + (c * w) ** 2)
    w = scipy.optimize.brentq(lambda w: k - m * w**2 + 0.75 * g * amp(w) ** 2 - d, 1.0, 2.0, xtol=1e-15)
    return w, amp(w)


@pytest.fixture(scope="module")
def duffing_branches():
    duff = hj.Duffing(**DUFF)
    kw = dict(harmonics=1, samples=16, max_points=800)
    coarse = hj.continuation(duff, 0.5, 2.0, max_step_omega=0.05, **kw)
    fine = hj.continuation(duff, 0.5, 2.0, max_step_omega=0.01, turn_deg=4.0, **kw)
    return duff, coarse, fine


def test_duffing_folds_and_peak_against_the_closed_form(duffing_branches):
    _, coarse, fine = duffing_branches
    expect = _closed_form_folds()
    w_peak, a_peak = _closed_form_peak()
    assert (w_peak, a_peak) == pytest.approx((1.266634, 2.841625), abs=1e-6)  # the closed form at DUFF, pinned
    for b in (coarse, fine):
        folds = b.bifurcations("fold")
        assert len(folds) == 2 and all(bool(p.converged) for p in folds)
        assert sorted(float(p.omega) for p in folds) == pytest.approx(expect, abs=1e-6)
        assert b.turning_points() == [float(p.omega) for p in folds]
        # Amplitude at the located fold solves the amplitude equation.
        for p in folds:
            c = np.asarray(p.coeffs)[:, 0]
            a2 = c[1] ** 2 + c[2] ** 2
            assert abs(_amplitude_equation(a2, float(p.omega))) < 1e-8
        peak = b.peak()
        assert float(peak.omega) == pytest.approx(w_peak, abs=1e-6)
        assert float(np.hypot(*np.asarray(peak.coeffs)[1:3, 0])) == pytest.approx(a_peak, abs=1e-6)
        assert float(peak.rms) == pytest.approx(a_peak / np.sqrt(2), abs=1e-6)
        # The located peak is not a grid point unless the grid hits it.
        assert float(peak.rms) >= float(np.max(b.to_numpy()["rms"])) - 1e-12


def test_located_points_do_not_depend_on_the_branch_resolution(duffing_branches):
    _, coarse, fine = duffing_branches
    assert len(coarse) < len(fine)
    a = [(p.kind, float(p.omega)) for p in coarse.bifurcations()]
    b = [(p.kind, float(p.omega)) for p in fine.bifurcations()]
    assert [k for k, _ in a] == [k for k, _ in b]
    assert np.allclose([w for _, w in a], [w for _, w in b], atol=1e-8, rtol=0)


def test_locate_bifurcation_evaluating_its_ends_gives_the_branch_located_folds(duffing_branches):
    """The continuation's locator takes a bracket's test values and multipliers from the branch
    (`BracketEnds`, no corrector pass or monodromy at the ends); the public
    `locate_bifurcation` evaluates both ends itself. Both give the same fold, and so does a
    bracket given the other way round (its test values swap sign with the chord)."""
    duff, coarse, _ = duffing_branches
    n = len(coarse)
    u = np.concatenate([np.asarray(coarse.unknowns)[:n], np.asarray(coarse.omega)[:n, None]], axis=1)
    folds = coarse.bifurcations("fold")
    for p in folds:
        for a, b in ((p.index - 1, p.index), (p.index, p.index - 1)):
            v, mu, g, ok, k = hj.locate_bifurcation(duff, coarse.hb, u[a], u[b], "fold")
            assert bool(ok) and int(k) > 0 and abs(float(g)) < 1e-3
            assert float(v[-1]) == pytest.approx(float(p.omega), abs=1e-9)
            modulus = lambda m: np.sort(np.abs(np.asarray(m)))
            assert modulus(mu) == pytest.approx(modulus(p.multipliers), abs=1e-8)
    # Ends of one sign bracket no zero: no iteration, not converged (one side of an RMS peak).
    v, _, g, ok, k = hj.locate_bifurcation(duff, coarse.hb, u[0], u[1], "fold")
    assert not bool(ok) and int(k) == 0
    assert min(abs(float(v[-1]) - float(u[i, -1])) for i in (0, 1)) < 1e-8
    with pytest.raises(ValueError, match="kind='turn'"):
        hj.locate_bifurcation(duff, coarse.hb, u[0], u[1], "turn")


def test_fold_system_vanishes_at_the_located_fold_and_newton_on_it_agrees(duffing_branches):
    duff, coarse, _ = duffing_branches
    hb = coarse.hb
    for p in coarse.bifurcations("fold"):
        u = jnp.concatenate([p.unknowns, p.omega[None]])
        g = fold_system(duff, hb, u)
        assert float(jnp.max(jnp.abs(g))) < 1e-7
        # Independent method: Newton on the augmented system [R; g] from a perturbed start.
        z = u * (1 + 1e-3)
        for _ in range(20):
            z = z - jnp.linalg.solve(jax.jacfwd(lambda v: fold_system(duff, hb, v))(z), fold_system(duff, hb, z))
        assert float(z[-1]) == pytest.approx(float(p.omega), abs=1e-9)
        jac = jax.jacfwd(lambda v: fold_system(duff, hb, v))(z)
        assert np.linalg.cond(np.asarray(jac)) < 1e8  # regular at a simple fold


# ----------------------------------------------------------------------------- Mathieu
@pytest.fixture(scope="module")
def mathieu_trace():
    hb = hj.HarmonicBalance(1, 8)

    @jax.jit
    def trace(delta):
        return jnp.trace(hj.monodromy(hj.Mathieu(delta, 0.1), hb, jnp.zeros((3, 1)), 1.0, 512))

    return lambda d: float(trace(jnp.asarray(d)))


@pytest.mark.parametrize("expect, bracket", [(0.198781, (0.15, 0.25)), (0.298719, (0.25, 0.35))])
def test_mathieu_period_doubling_boundaries(mathieu_trace, expect, bracket):
    """The δ = 1/4 tongue's boundaries (trace Φ = -2) at ε = 0.1 and Ω = 1, by Brent in δ; the
    continuation in Ω of the trivial solution of that Mathieu equation must locate its
    period doubling at Ω = 1."""
    delta = scipy.optimize.brentq(lambda d: mathieu_trace(d) + 2.0, *bracket, xtol=1e-13)
    assert abs(delta - expect) < 2e-6
    sys = hj.Mathieu(delta, 0.1)
    b = hj.continuation(sys, 0.95, 1.05, harmonics=1, samples=8, floquet_steps=512, max_points=200)
    pds = b.bifurcations("period-doubling")
    assert len(pds) == 1 and bool(pds[0].converged)
    assert float(pds[0].omega) == pytest.approx(1.0, abs=1e-6)
    mu = np.asarray(pds[0].multipliers)
    # Undamped, the pair meets at -1 (a double multiplier, sensitive as the square root).
    assert np.max(np.abs(mu + 1)) < 1e-5 and abs(np.prod(1 + mu)) < 1e-10
    u = jnp.concatenate([pds[0].unknowns, pds[0].omega[None]])
    assert float(jnp.max(jnp.abs(period_doubling_system(sys, b.hb, u, floquet_steps=512)))) < 1e-6
    # No Neimark-Sacker points from the undamped pair that stays on the unit circle.
    assert not b.bifurcations("neimark-sacker")


# ----------------------------------------------------------------------------- gear pair
@pytest.fixture(scope="module")
def baseline():
    return hj.preset("ch3-baseline"), hj.continuation(hj.preset("ch3-baseline"), 0.2, 2.5, harmonics=8)


def test_baseline_folds_once_and_segments_end_at_located_points(baseline):
    _, b = baseline
    folds = b.bifurcations("fold")
    w = [float(p.omega) for p in folds]
    assert len(w) == 4 and w[0] > w[1] < w[2] > w[3]
    assert b.turning_points() == w
    # No repeated fold: distinct folds differ in Ω or in the state (0.567 and 0.568 are the
    # lower impact fold and the return fold of the upper branch).
    for i, p in enumerate(folds):
        for q in folds[i + 1 :]:
            assert abs(float(p.omega) - float(q.omega)) > 2e-3 or abs(float(p.rms) - float(q.rms)) > 0.1
    located = {float(p.omega) for p in b.bifurcations()}
    segs = b.segments()
    assert len(segs) >= 3
    for s1, s2 in zip(segs[:-1], segs[1:]):
        assert s1.stable != s2.stable
        assert s1.omega[-1] == s2.omega[0] and s1.rms[-1] == s2.rms[0]  # shared end point
        if s1.stop is not None:
            assert float(s1.stop.omega) in located and s1.omega[-1] == float(s1.stop.omega)
    pd = b.unstable_ranges("period-doubling")
    assert pd and all(lo < hi for lo, hi in pd)
    ends = {lo for lo, _ in pd} | {hi for _, hi in pd}
    assert ends <= located | {0.2, 2.5}


def _golden_extremum(system, hb, u_a, u_b, value, rising: bool, tol: float = 1e-13) -> tuple[float, float]:
    """``(value, Ω)`` at the extremum of `value(u)` (Ω, the RMS) on the curve between two
    branch points, by golden section on the corrected points ``d · (u - u_a) = s`` (``d`` the
    chord): independent of the locator's test functions, its steps and its stopping rule, and
    blind to whether the value is smooth or has a corner there. (scipy's bounded search stops at
    sqrt(eps) |s|: the peak's RMS to 4.5e-12 instead of 2.8e-13, too near this test's 1e-11.)"""
    from hypoidjax._solvers.bifurcation import bordered_newton

    frozen, shape = system.frozen(), tuple(hb.unknown_shape(system))
    length = float(np.linalg.norm(u_b - u_a))
    d = jnp.asarray((u_b - u_a) / length)

    @jax.jit
    def at(s):
        u = bordered_newton(frozen, hb, shape, u_a + s * d, d, 1e-10, 40)[0]
        return value(u), u[-1]

    sign = -1.0 if rising else 1.0
    f = lambda s: sign * float(at(s)[0])
    g = (np.sqrt(5) - 1) / 2
    lo, hi = 0.0, length
    x1, x2 = hi - g * (hi - lo), lo + g * (hi - lo)
    f1, f2 = f(x1), f(x2)
    while hi - lo > tol:
        if f1 < f2:
            hi, x2, f2 = x2, x1, f1
            x1 = hi - g * (hi - lo)
            f1 = f(x1)
        else:
            lo, x1, f1 = x1, x2, f2
            x2 = lo + g * (hi - lo)
            f2 = f(x2)
    v, w = at(x1 if f1 < f2 else x2)
    return float(v), float(w)


def test_baseline_folds_and_peak_at_corners_are_located_to_omega_tol(baseline):
    """The baseline's folds and its RMS peak are corners of the AFT branch (a sample crossing the
    backlash's kink: at the lower impact fold the tangent's Ω-component jumps from 4.9e-3 to
    -1.6e-3 and never vanishes). The corner steps close the bracket to `omega_tol` = 1e-9 and
    the last pass solves the corner itself: within 1e-10 of the extremum of Ω (of the RMS) on the
    curve by golden section (1.6e-12 seen). Regula falsi's bracket, closed in Ω but only to
    sqrt(omega_tol) in s, left the folds up to 1.08e-9 (here), 2.1e-9 (R = 16) and 5.8e-9 (the
    light rotor) from it."""
    from hypoidjax._solvers.bifurcation import _rms

    system, b = baseline
    n, hb = len(b), b.hb
    u = jnp.asarray(np.concatenate([np.asarray(b.unknowns)[:n], np.asarray(b.omega)[:n, None]], axis=1))
    slope = np.asarray(b.domega_ds)
    for p in b.bifurcations("fold"):
        i = p.index
        assert np.sign(slope[i - 1]) != np.sign(slope[i])
        _, w = _golden_extremum(system, hb, u[i - 1], u[i], lambda v: v[-1], rising=slope[i - 1] > 0)
        assert bool(p.converged) and abs(float(p.omega) - w) < 1e-10, (i, float(p.omega) - w)
    peak = b.peak()
    shape = tuple(hb.unknown_shape(system))
    rms = lambda v: _rms(system.frozen(), hb, v, shape, 0)
    i = peak.index
    assert bool(peak.converged) and 0 < i < n
    value, w = _golden_extremum(system, hb, u[i - 1], u[i], rms, rising=True)
    assert abs(float(peak.omega) - w) < 1e-10 and float(peak.rms) == pytest.approx(value, rel=1e-11, abs=0)


def test_folds_located_coarsely_first_give_the_points_of_locating_each_fully(monkeypatch):
    """Folds that may merge are located to 1e-6 first and again to `omega_tol` only if kept: the
    kept points are bit for bit those of locating every fold to `omega_tol` (the TE 0.225 pair
    at R = 8 turns back and forth at its impact corners: 10 fold brackets, 9 of them close)."""
    from hypoidjax._solvers import continuation as C

    system = hj.preset("ch4-te-0.225")
    b = hj.continuation(system, 0.2, 2.5, harmonics=8)
    assert len(C._fold_neighbours(C._brackets(b, True), np.asarray(b.omega)[: len(b)], 2e-3)) >= 4
    monkeypatch.setattr(C, "_COARSE_OMEGA_TOL", 0.0)  # every fold to omega_tol, the merge after
    full = hj.continuation(system, 0.2, 2.5, harmonics=8)
    assert len(b.bifurcations("fold")) == 2
    for p, q in zip(b.bifurcations(), full.bifurcations(), strict=True):
        assert (p.kind, p.index, float(p.omega)) == (q.kind, q.index, float(q.omega))
        assert np.array_equal(np.asarray(p.coeffs), np.asarray(q.coeffs)) and bool(p.converged)


def test_locating_in_batches_of_any_size_gives_the_same_points(monkeypatch):
    """The brackets are located `LOCATE_BATCH` to a compiled call, in rounds (padding slots
    stop at once): in batches of 3 (the TE 0.225 pair's 10 fold brackets in four calls, the peak's sides in a
    later call than the brackets) the located points and the peak are those of one batch, and
    each is converged."""
    from hypoidjax._solvers import continuation as C
    from hypoidjax._solvers.bifurcation import _locate_round

    system = hj.preset("ch4-te-0.225")
    one = hj.continuation(system, 0.2, 2.5, harmonics=8)
    calls = []  # (batch, first round)
    monkeypatch.setattr(C, "LOCATE_BATCH", 3)
    monkeypatch.setattr(C, "_locate_round", lambda *a: calls.append((a[2].shape[0], bool(a[-1]))) or _locate_round(*a))
    small = hj.continuation(system, 0.2, 2.5, harmonics=8)
    assert len(C._brackets(one, True)) + 2 > 3 and sum(f for _, f in calls) >= 4 and {b for b, _ in calls} == {3}
    assert len(one.bifurcations()) >= 3
    # Bit for bit with XLA's optimisations; to rounding (5e-15 seen) at LLVM level 0, which
    # compiles the slot's code differently for the two batch sizes.
    for p, q in zip(one.bifurcations() + [one.peak()], small.bifurcations() + [small.peak()], strict=True):
        assert (p.kind, p.index) == (q.kind, q.index) and bool(p.converged)
        assert abs(float(p.omega) - float(q.omega)) <= 1e-13
        np.testing.assert_allclose(np.asarray(p.coeffs), np.asarray(q.coeffs), rtol=0, atol=1e-13)
        np.testing.assert_allclose(np.asarray(p.multipliers), np.asarray(q.multipliers), rtol=0, atol=1e-12)


def test_a_merge_within_the_coarse_tolerance_of_its_threshold_is_undecided():
    """`_merge_is_decided` refuses coarse folds whose clusters or extremes could change within
    twice their tolerance (they are then all located to `omega_tol` before merging)."""
    from types import SimpleNamespace

    from hypoidjax._solvers.continuation import _merge_folds, _merge_is_decided

    fold = lambda i, w: SimpleNamespace(kind="fold", index=i, omega=w, coeffs=np.ones((3, 1)))
    slope = np.array([1.0] * 10)  # increasing Ω before every fold: a cluster keeps its largest Ω
    apart = [fold(2, 1.0), fold(5, 1.0 + 2e-3 + 1e-5)]  # 1e-5 beyond the merge distance
    assert _merge_is_decided(apart, slope, 2e-3, 1e-6) and not _merge_is_decided(apart, slope, 2e-3, 1e-5)
    assert len(_merge_folds(apart, slope, 2e-3)) == 2
    tie = [fold(2, 1.0), fold(5, 1.0 + 1e-4), fold(8, 1.0 + 1e-4 - 1e-6)]  # one cluster, its top two 1e-6 apart
    assert len(_merge_folds(tie, slope, 2e-3)) == 1
    assert _merge_is_decided(tie, slope, 2e-3, 1e-7) and not _merge_is_decided(tie, slope, 2e-3, 1e-6)


def _shoot(system, y, omega, iters=8):
    """Periodic orbit by Newton on the period map ``P(y) - y`` (diffrax, central differences).

    The difference step is 1e-4: with the default 1e-6 the adaptive steps through the impacts
    make the period map rough at the integration tolerance: det(Φ + I) moved by 6e-5 for a
    2e-13 change of Ω, and the secant's zero by up to 1e-4 (2e-7 - 5e-7 from the harmonic
    balance's at 1e-4 and 1e-5)."""
    from hypoidjax._solvers.floquet import _period_map

    period = system.period(jnp.asarray(omega))
    for _ in range(iters):
        py = _period_map(system, y[None], jnp.asarray(omega), period, 1e-11)[0]
        mono = hj.flow_monodromy(system, y, omega, eps=1e-4)
        y = y - jnp.linalg.solve(mono - jnp.eye(y.shape[0]), py - y)
    return y, hj.flow_monodromy(system, y, omega, eps=1e-4)


@pytest.mark.slow
def test_baseline_period_doubling_points_against_shooting():
    """The end of the period-doubling range near Ω = 1.8: the harmonic-balance located point
    against the zero of det(Φ + I) of the exact flow map (Newton shooting, diffrax), located by
    the secant method in Ω."""
    pair = hj.preset("ch3-baseline")
    b = hj.continuation(pair, 1.5, 2.5, harmonics=16)
    pds = b.bifurcations("period-doubling")
    assert len(pds) == 1
    w_hbm = float(pds[0].omega)
    assert w_hbm < 1.82
    c = np.asarray(pds[0].coeffs)
    y = jnp.asarray([c[0, 0] + c[1::2, 0].sum(), w_hbm * np.sum(np.arange(1, 17) * c[2::2, 0])])

    def test_fn(w):
        nonlocal y
        y, mono = _shoot(pair, y, w)
        return float(jnp.linalg.det(mono + jnp.eye(2)))

    w0, w1 = w_hbm - 2e-3, w_hbm + 2e-3
    g0, g1 = test_fn(w0), test_fn(w1)
    assert g0 * g1 < 0
    for _ in range(6):
        w2 = w1 - g1 * (w1 - w0) / (g1 - g0)
        w0, g0, w1, g1 = w1, g1, w2, test_fn(w2)
    assert abs(w1 - w_hbm) < 5e-6  # measured 2e-7 - 5e-7 (R = 16 truncation; the secant's noise)
