"""Implicit sensitivities against central finite differences of re-solved problems.

Every derivative (forward mode and reverse mode) is compared with ``(y(p + h) - y(p - h)) / 2h``
where ``y(p ± h)`` is a fresh Newton solve of the same defining system at the perturbed system.
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import hypoidjax as hj
from hypoidjax._workflows import sensitivity as S


H = 1e-6
RTOL = 1e-5


def fd(fn, system, where, index=None, h=H):
    """Central difference of ``fn(system)`` in the leaf `where(system)` (element `index`; scaled step)."""
    p = where(system)
    e = jnp.ones_like(p) if index is None else jnp.zeros_like(p).at[index].set(1.0)
    step = h * max(1.0, float(jnp.max(jnp.abs(p * e))))
    up = fn(eqx.tree_at(where, system, p + step * e))
    dn = fn(eqx.tree_at(where, system, p - step * e))
    return (np.asarray(up) - np.asarray(dn)) / (2 * step)


def assert_close(a, b, rtol=RTOL, atol=1e-9):
    np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=rtol, atol=atol)


@pytest.fixture(scope="module")
def duffing():
    sysd = hj.Duffing()
    br = hj.continuation(sysd, 0.5, 2.0, harmonics=5, stability=False)
    return sysd, br


@pytest.mark.slow
def test_fixed_omega_forward_reverse_duffing(duffing):
    sysd, br = duffing
    hb = br.hb
    x0 = br.coeffs[int(br.n_points) // 2]

    def rms(s, w=1.2):
        sol = S.solve_periodic(s, w, hb, x0)
        return S.response(s, hb, sol.coeffs, sol.omega, "rms")

    value, grads = S.sensitivities(rms, sysd)
    _, jac = S.sensitivities(lambda s: jnp.stack([rms(s)]), sysd, mode="forward")
    for name in ("mu", "c", "kappa", "gamma", "P"):
        where = lambda s, n=name: getattr(s, n)
        ref = fd(rms, sysd, where)
        assert_close(getattr(grads, name), ref)
        assert_close(getattr(jac, name)[0], ref)
    # Ω is an input too: d rms / dΩ at fixed parameters.
    d_omega = jax.grad(lambda w: rms(sysd, w))(jnp.asarray(1.2))
    assert_close(d_omega, (rms(sysd, 1.2 + H) - rms(sysd, 1.2 - H)) / (2 * H))
    assert float(value) > 0


@pytest.fixture(scope="module")
def pair_point():
    p = hj.preset("ch3-baseline")
    hb = hj.HarmonicBalance(6)
    sol = hj.solve_hbm(p, 1.5, hb)
    assert bool(sol.converged)
    return p, hb, sol.coeffs


@pytest.mark.parametrize("measure", ["rms", "max", "mean"])
def test_fixed_omega_pair_every_leaf(pair_point, measure):
    p, hb, x0 = pair_point

    def f(s):
        sol = S.solve_periodic(s, 1.5, hb, x0)
        return S.response(s, hb, sol.coeffs, sol.omega, measure)

    value, grads = S.sensitivities(f, p)
    rows = {r["parameter"]: r for r in S.sensitivity_rows(p, grads, value, measure)}
    assert {"zeta", "Tp", "eta", "k_d.coeffs[1]", "te.coeffs[2]", "lam_gd.coeffs[0]"} <= set(rows)
    checks = {
        "zeta": (lambda s: s.zeta, None),
        "Tp": (lambda s: s.Tp, None),
        "Tg": (lambda s: s.Tg, None),
        "eta": (lambda s: s.eta, None),
        "k_d.coeffs[1]": (lambda s: s.k_d.coeffs, 1),
        "te.coeffs[2]": (lambda s: s.te.coeffs, 2),
        "lam_pd.coeffs[0]": (lambda s: s.lam_pd.coeffs, 0),
    }
    for name, (where, index) in checks.items():
        ref = fd(f, p, where, index)
        assert_close(rows[name]["derivative"], ref, atol=1e-8)
        pv = float(where(p) if index is None else where(p)[index])
        assert_close(rows[name]["normalised"], pv / float(value) * ref, atol=1e-8)


@pytest.mark.slow
def test_peak_forward_reverse_duffing(duffing):
    sysd, br = duffing
    x0, w0, tau = S.peak_start(sysd, br)

    def peak(s):
        pt = S.resonance_peak(s, br.hb, x0, w0, tau)
        assert bool(pt.converged)
        return jnp.stack([pt.omega, pt.value])

    pt = S.resonance_peak(sysd, br.hb, x0, w0, tau)
    # The peak is where d rms / ds = 0: the refined value beats every branch point.
    assert float(pt.value) >= float(np.max(np.asarray(br.rms)[: int(br.n_points)])) - 1e-12
    for name in ("c", "gamma", "P"):
        where = lambda s, n=name: getattr(s, n)
        ref = fd(peak, sysd, where)
        fwd = jax.jacfwd(lambda v: peak(eqx.tree_at(where, sysd, v)))(where(sysd))
        rev = jax.grad(lambda v: peak(eqx.tree_at(where, sysd, v))[1])(where(sysd))
        assert_close(fwd, ref)
        assert_close(rev, ref[1])


@pytest.mark.slow
def test_fold_forward_reverse_duffing(duffing):
    sysd, br = duffing
    hb = br.hb
    points = [p for p, _ in S.branch_bifurcation_points(sysd, br, "fold")]
    assert len(points) == 2 and all(bool(p.converged) for p in points)
    # Both folds lie where the branch's dΩ/ds changes sign (to the branch's resolution).
    assert_close(sorted(float(p.omega) for p in points), sorted(br.turning_points(0.0)), rtol=2e-3)
    starts = [s[0] for s in S.bifurcation_starts(sysd, br, "fold")]
    for (x0, w0), pt in zip(starts, points):
        # The continuous-time definition (multiplier +1) gives the same point.
        mono = S.bifurcation_point(sysd, hb, x0, w0, "fold", test="monodromy")
        assert abs(float(mono.omega) - float(pt.omega)) < 1e-7

        def fold(s, x0=x0, w0=w0):
            q = S.bifurcation_point(s, hb, x0, w0, "fold")
            return jnp.stack([q.omega, q.value])

        where = lambda s: s.c
        ref = fd(fold, sysd, where)
        assert_close(jax.jacfwd(lambda v: fold(eqx.tree_at(where, sysd, v)))(sysd.c), ref)
        assert_close(jax.grad(lambda v: fold(eqx.tree_at(where, sysd, v))[0])(sysd.c), ref[0])


@pytest.mark.slow
def test_period_doubling_pair_forward_reverse():
    p = hj.preset("ch3-baseline")
    br = hj.continuation(p, 1.5, 2.5, harmonics=8)
    pts = [q for q, _ in S.branch_bifurcation_points(p, br, "period-doubling")]
    assert pts and all(bool(q.converged) for q in pts)
    start = S.bifurcation_starts(p, br, "period-doubling")[0][0]
    q = pts[0]
    # At the located point a Floquet multiplier sits at -1.
    mono = hj.monodromy(p, br.hb, q.x.reshape(br.hb.unknown_shape(p)), q.omega, 64)
    assert float(jnp.min(jnp.abs(jnp.linalg.eigvals(mono) + 1))) < 1e-8

    def pd(s):
        r = S.bifurcation_point(s, br.hb, *start, "period-doubling")
        return jnp.stack([r.omega, r.value])

    # One compiled JVP (called with a tangent per leaf) and one gradient of all leaves: the
    # located point's program is large, and compiling it once per leaf and mode (six times)
    # took minutes; jacfwd's vmap of it aborted inside XLA's compile.
    params, static = eqx.partition(p, eqx.is_inexact_array)
    of = lambda prm: pd(eqx.combine(prm, static))
    jvp = jax.jit(lambda prm, t: jax.jvp(of, (prm,), (t,))[1])
    grads = jax.jit(jax.grad(lambda prm: of(prm)[0]))(params)
    zeros = jax.tree_util.tree_map(jnp.zeros_like, params)
    pd_jit = jax.jit(lambda prm: of(prm))
    for where in (lambda s: s.zeta, lambda s: s.Tp, lambda s: s.eta):
        ref = fd(lambda s: pd_jit(eqx.filter(s, eqx.is_inexact_array)), p, where)
        fwd = jvp(params, eqx.tree_at(where, zeros, jnp.ones_like(where(params))))
        assert_close(fwd, ref, atol=1e-7)
        assert_close(where(grads), ref[0], atol=1e-7)


def test_second_compound_eigenvalues():
    a = np.random.default_rng(0).normal(size=(4, 4))
    mu = np.linalg.eigvals(a)
    prods = np.sort_complex(np.array([mu[i] * mu[j] for i in range(4) for j in range(i + 1, 4)]))
    got = np.sort_complex(np.linalg.eigvals(np.asarray(S.second_compound(jnp.asarray(a)))))
    np.testing.assert_allclose(got, prods, rtol=1e-10, atol=1e-12)


def test_unknown_measure_refused(pair_point):
    p, hb, x0 = pair_point
    with pytest.raises(ValueError, match="measure='peak'"):
        S.response(p, hb, x0, 1.5, "peak")
