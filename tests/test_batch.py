"""Batched solves over stacked parameter sets agree with the loop over the same sets."""

import jax.numpy as jnp
import numpy as np
import pytest

import hypoidjax as hj
from hypoidjax._workflows import batch as B


GRID = [[0.03, 0.1], [0.05, 0.1], [0.04, 0.2]]


@pytest.fixture(scope="module")
def stacked():
    return B.parameter_grid(hj.preset("ch3-baseline"), lambda s: (s.zeta, s.Tp), GRID)


def test_parameter_grid_sets_each_member(stacked):
    assert B.batch_size(stacked) == 3
    for i, (zeta, tp) in enumerate(GRID):
        m = B.unstack(stacked, i)
        assert float(m.zeta) == zeta and float(m.Tp) == tp
        assert float(m.eta) == 0.75


def test_batched_solve_hbm_matches_loop(stacked):
    hb = hj.HarmonicBalance(4)
    sol = B.batched_solve_hbm(stacked, 1.5, hb)
    ref = B.looped(hj.solve_hbm, stacked, 1.5, hb, damped_fallback=False)
    assert np.all(np.asarray(sol.converged))
    for i, r in enumerate(ref):
        np.testing.assert_allclose(np.asarray(sol.coeffs[i]), np.asarray(r.coeffs), rtol=1e-12, atol=1e-12)
    # Different parameters give different solutions (the batch is not one system repeated).
    assert float(jnp.max(jnp.abs(sol.coeffs[0] - sol.coeffs[1]))) > 1e-3


@pytest.mark.slow
def test_batched_continuation_matches_loop(stacked):
    kw = dict(harmonics=4, max_points=80, stability=False)
    br = B.batched_continuation(stacked, 1.2, 2.0, **kw)
    for i in range(3):
        ref = hj.continuation(B.unstack(stacked, i), 1.2, 2.0, locate=False, **kw)
        n = int(ref.n_points)
        assert int(br.n_points[i]) == n and ref.ok
        np.testing.assert_allclose(np.asarray(br.omega[i])[:n], np.asarray(ref.omega)[:n], rtol=1e-11, atol=1e-12)
        np.testing.assert_allclose(np.asarray(br.rms[i])[:n], np.asarray(ref.rms)[:n], rtol=1e-10, atol=1e-12)


def test_stack_refuses_mismatched_systems():
    with pytest.raises(ValueError, match="system 1 differs"):
        B.stack_systems([hj.Duffing(), hj.Mathieu()])
    with pytest.raises(ValueError, match="2 columns; expected 1"):
        B.parameter_grid(hj.Duffing(), lambda s: s.c, [[0.1, 0.2]])
