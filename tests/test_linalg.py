"""`hypoidjax._linalg`: the LAPACK-free small solves used under batches, and that they are used.

jaxlib 0.10's batched CPU LAPACK kernels wait on XLA's own thread pool; two of them at once
(the pinion's and the gear's support solves under one vmap over record samples) hung the
chapter 5 backlash study on a 2-core machine. These tests check the replacement's values and
derivatives, that the rotor's batched observables hold no LAPACK factorisation any more, and
that two concurrent batched solves in one loop finish.
"""

import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import hypoidjax as hj
from hypoidjax import _linalg


RNG = np.random.default_rng(7)
A = RNG.normal(size=(4, 9, 9)) + 3 * np.eye(9)
B = RNG.normal(size=(4, 9))


@pytest.mark.parametrize("complex_", [False, True])
def test_solve_and_inverse_equal_lapack(complex_):
    a = A + 1j * RNG.normal(size=A.shape) if complex_ else A
    b = B + 1j * RNG.normal(size=B.shape) if complex_ else B
    x = _linalg.solve(a, b)
    np.testing.assert_allclose(x, np.linalg.solve(a, b[..., None])[..., 0], rtol=1e-12, atol=1e-13)
    bm = np.stack([b, 2 * b], axis=-1)
    np.testing.assert_allclose(_linalg.solve(a, bm), np.linalg.solve(a, bm), rtol=1e-12, atol=1e-13)
    np.testing.assert_allclose(_linalg.inv(a[0]), np.linalg.inv(a[0]), rtol=1e-12, atol=1e-13)
    # a pivot is needed: a zero on the diagonal
    p = np.array([[0.0, 2.0], [3.0, 1.0]])
    np.testing.assert_allclose(_linalg.solve(p, np.array([2.0, 4.0])), [1.0, 1.0], rtol=1e-14)


def test_derivatives_equal_those_of_jnp_solve():
    def f(solver):
        return lambda a, b: jnp.sum(jnp.sin(solver(a, b)))

    ours = f(_linalg.solve)
    ref = f(lambda a, b: jnp.linalg.solve(a, b[..., None])[..., 0])
    grad = lambda f: jax.jit(jax.grad(f, argnums=(0, 1)))
    for g_ours, g_ref in zip(grad(ours)(A, B), grad(ref)(A, B)):
        np.testing.assert_allclose(g_ours, g_ref, rtol=1e-10, atol=1e-12)
    da, db = RNG.normal(size=A.shape), RNG.normal(size=B.shape)
    t_ours = jax.jit(lambda *x: jax.jvp(ours, (A, B), x)[1])(da, db)
    t_ref = jax.jit(lambda *x: jax.jvp(ref, (A, B), x)[1])(da, db)
    np.testing.assert_allclose(t_ours, t_ref, rtol=1e-10)


_LAPACK = re.compile(r"=\s+(lu|cholesky|triangular_solve|eig|eigh|qr|svd)\b")


def _batched_lapack_lines(closed_jaxpr, batch):
    """Lines of the printed jaxpr with a LAPACK-backed primitive on a `batch`-leading operand."""
    return [ln for ln in str(closed_jaxpr).splitlines() if _LAPACK.search(ln) and f"[{batch}," in ln]


@pytest.mark.slow  # building the time-varying rotor takes 10 s
def test_batched_rotor_observables_and_field_hold_no_batched_lapack_call():
    rotor = hj.table_5_1_rotor(load="light", bearings="tv")
    n = rotor.ndof
    y = jnp.concatenate([rotor.reference_state(), jnp.zeros(n)])
    ts = jnp.linspace(0.0, 1.0, 16)
    obs = jax.make_jaxpr(lambda t: jax.vmap(lambda tt: rotor.observables(tt, y[:n], y[n:], 1.0))(t))(ts)
    field = jax.make_jaxpr(lambda t: jax.vmap(lambda tt: rotor.vector_field(tt, y, 1.0))(t))(ts)
    assert not re.search(r"=\s+lu\b", str(obs))
    # the field inverts the constant mass matrix once (unbatched); nothing else
    assert _batched_lapack_lines(obs, 16) == [] and _batched_lapack_lines(field, 16) == []
    assert len(re.findall(r"=\s+lu\b", str(field))) == 1


def test_two_concurrent_batched_solves_in_a_loop_finish():
    n, batch = 12, 512  # the size that hung with jnp.linalg.solve on 2 cores
    a = jnp.eye(n) * 2 + 0.1 * jnp.ones((batch, n, n))

    def body(i, c):
        x, y = c
        return 0.5 * (x + 1e-3 * _linalg.solve(a + i * 1e-9, x)), 0.5 * (y + 1e-3 * _linalg.solve(a.mT + i, y))

    x, y = jax.jit(lambda x: jax.lax.fori_loop(0, 20, body, (x, x)))(jnp.ones((batch, n)))
    assert np.all(np.isfinite(x)) and np.all(np.isfinite(y))
