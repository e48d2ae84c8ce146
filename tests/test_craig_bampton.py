"""Craig-Bampton reduction (eqs 7.1-7.4): exact with all modes, convergent, loads, damping."""

import jax
import numpy as np
import pytest
import scipy.linalg

import hypoidjax as hj


def _chain(n=12, seed=0):
    """A spring-mass chain grounded at DOF 0 with random masses and springs."""
    rng = np.random.default_rng(seed)
    m, k = rng.uniform(0.5, 2.0, n), rng.uniform(1e5, 5e5, n)
    K = np.zeros((n, n))
    K[0, 0] += k[0]
    for j in range(1, n):
        K[np.ix_([j - 1, j], [j - 1, j])] += k[j] * np.array([[1, -1], [-1, 1]])
    return np.diag(m), K


def _freqs(K, M):
    """Reference eigen-solver (scipy, independent of the library's)."""
    return np.sqrt(np.clip(scipy.linalg.eigh(np.asarray(K), np.asarray(M), eigvals_only=True), 0, None))


def test_all_modes_kept_is_exact():
    M, K = _chain()
    C = 1e-4 * K + 0.3 * M
    cb = hj.craig_bampton(M, K, [11, 5], n_modes=10, C=C)
    assert np.allclose(_freqs(cb.K, cb.M), _freqs(K, M), rtol=1e-10)
    # Same FRF at every DOF, through the load and expansion transformations.
    f = np.linspace(1.0, 150.0, 25)
    H = hj.receptance(M, C, K, f, None, [11])[:, :, 0]
    Hr = hj.receptance(cb.M, cb.C, cb.K, f, None, None)
    red = np.einsum("nr,krs,s->kn", np.asarray(cb.transform), Hr, np.asarray(cb.load(np.eye(12)[11])))
    assert np.allclose(red, H, rtol=1e-9)


def test_low_frequencies_converge_as_modes_are_added():
    M, K = _chain(30, seed=1)
    full = _freqs(K, M)
    errs = []
    for k in (3, 6, 12, 24):
        rf = _freqs(*(lambda cb: (cb.K, cb.M))(hj.craig_bampton(M, K, [29], n_modes=k)))
        errs.append(np.abs(rf[:3] / full[:3] - 1).max())
        # Rayleigh-Ritz: reduced frequencies bound the full ones from above.
        assert np.all(rf >= full[: rf.size] * (1 - 1e-10))
    assert all(e2 < e1 for e1, e2 in zip(errs, errs[1:]))
    assert errs[-1] < 1e-5 and errs[0] > 100 * errs[-1]


def test_static_constraint_modes_and_interface_identity():
    M, K = _chain()
    b = [11, 3]
    cb = hj.craig_bampton(M, K, b, n_modes=2)
    Psi = np.asarray(cb.transform)
    assert np.allclose(Psi[b, :2], np.eye(2)) and np.allclose(Psi[b, 2:], 0)
    # Constraint mode j: static response to a unit interface displacement, no interior force.
    F = K @ Psi[:, :2]
    interior = [i for i in range(12) if i not in b]
    assert np.allclose(F[interior], 0, atol=1e-6)
    # Reduced stiffness of the constraint modes is the Guyan (static) condensation.
    Kbb = K[np.ix_(b, b)] - K[np.ix_(b, interior)] @ np.linalg.solve(
        K[np.ix_(interior, interior)], K[np.ix_(interior, b)]
    )
    assert np.allclose(np.asarray(cb.K)[:2, :2], Kbb)
    assert np.allclose(np.asarray(cb.K)[:2, 2:], 0, atol=1e-6)


def test_modal_damping_on_retained_modes():
    M, K = _chain()
    cb = hj.craig_bampton(M, K, [11], n_modes=3, zeta=[0.01, 0.02, 0.03])
    C = np.asarray(cb.C)
    assert np.allclose(np.diag(C)[1:], 2 * np.array([0.01, 0.02, 0.03]) * np.asarray(cb.omega))
    assert np.allclose(C[0], 0) and np.allclose(C - np.diag(np.diag(C)), 0)


def test_beam_reduction_converges_to_full_beam():
    beam = hj.uniform_beam(1.0, hj.tube_section(0.03, 0.002), 20, euler_bernoulli=True)
    K, M = beam.assemble()
    # Bending in x-z only (ux, θy) keeps the problem small; the interface is the tip.
    keep = np.ravel(6 * np.arange(21)[:, None] + np.array([0, 4]))
    K, M = K[np.ix_(keep, keep)], M[np.ix_(keep, keep)]
    full = _freqs(K, M)[2:6]  # free-free: two rigid-body modes
    last = [40, 41]
    prev = np.inf
    for k in (4, 8, 16):
        cb = hj.craig_bampton(M, K, last, n_modes=k)
        err = np.abs(_freqs(cb.K, cb.M)[2:6] / full - 1).max()
        assert err < prev
        prev = err
    assert prev < 1e-3
    cb = hj.craig_bampton(M, K, last, n_modes=40)
    assert np.allclose(_freqs(cb.K, cb.M)[2:], _freqs(K, M)[2:], rtol=1e-8)


def test_reduced_frequency_is_differentiable():
    M, K = _chain(8)

    def f1(scale):
        cb = hj.craig_bampton(M, K * scale, [7], n_modes=2)
        return cb.natural_frequencies()[0]

    g = jax.grad(f1)(1.0)
    assert np.isclose(g, 0.5 * f1(1.0), rtol=1e-6)  # ω ∝ sqrt(scale)


def test_bad_input_refused():
    M, K = _chain()
    with pytest.raises(ValueError, match="interface_dofs"):
        hj.craig_bampton(M, K, [12], 2)
    with pytest.raises(ValueError, match="interface_dofs"):
        hj.craig_bampton(M, K, [3, 3], 2)
    with pytest.raises(ValueError, match="n_modes"):
        hj.craig_bampton(M, K, [3], 12)
    with pytest.raises(ValueError, match="n_modes"):
        hj.craig_bampton(M, K, [3], -1)
    with pytest.raises(ValueError, match="zeta"):
        hj.craig_bampton(M, K, [3], 2, zeta=-0.01)
    with pytest.raises(ValueError, match=r"craig_bampton\(K=...\)"):
        hj.craig_bampton(M, K[:3, :3], [3], 2)
