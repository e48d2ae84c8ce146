"""Small dense linear solves written in plain XLA operations (no LAPACK custom call).

jaxlib 0.10's CPU LAPACK kernels (``getrf``, ``trsm``, ...) split a large batch over XLA's
intra-op thread pool and block the calling pool thread until the pieces are done. When two
such calls run at once, as the pinion's and the gear's support solves do under one `jax.vmap`
over the samples of a record or of an AFT grid, they can hold every thread of a 2-core pool
while their pieces wait in its queue: the process hangs with all threads asleep. The
component and condensation code, which runs under such batches, solves its small systems
with [`solve`][hypoidjax._linalg.solve] instead: Gauss-Jordan elimination with partial
pivoting in a `fori_loop`, differentiable (forward and reverse) through
`jax.lax.custom_linear_solve`, like `jnp.linalg.solve`.
"""

import jax
import jax.numpy as jnp


def _eliminate(a, rhs):
    """``a⁻¹ rhs`` by Gauss-Jordan elimination with row pivoting; `a` ``(n, n)``, `rhs` ``(n, k)``."""
    n = a.shape[0]
    m = jnp.concatenate([a, rhs], axis=1)
    rows = jnp.arange(n)

    def step(k, m):
        col = jnp.abs(m[:, k])
        p = jnp.argmax(jnp.where(rows >= k, col, -jnp.inf))
        m = m[jnp.where(rows == k, p, jnp.where(rows == p, k, rows))]
        pivot = m[k] / m[k, k]
        factors = jnp.where(rows == k, 0.0, m[:, k])
        return (m - factors[:, None] * pivot[None, :]).at[k].set(pivot)

    return jax.lax.fori_loop(0, n, step, m)[:, n:]


def _solve_2d(a, b):
    a_fixed = jax.lax.stop_gradient(a)
    return jax.lax.custom_linear_solve(
        lambda x: a @ x,
        b,
        solve=lambda _, r: _eliminate(a_fixed, r),
        transpose_solve=lambda _, r: _eliminate(a_fixed.T, r),
    )


@jax.jit
def solve(a, b):
    """``x`` with ``a x = b``, batched over leading dimensions like `jnp.linalg.solve`.

    `a` ``(..., n, n)``; `b` ``(..., n)`` (a vector per matrix) or ``(..., n, k)``. Meant for
    the small systems of components (n up to a few hundred); results agree with LAPACK's to
    rounding for well-conditioned `a`. Jitted, so that eager calls (construction of components)
    compile once per shape.
    """
    a = jnp.asarray(a)
    b = jnp.asarray(b)
    if b.ndim == a.ndim - 1:
        return jnp.vectorize(lambda aa, bb: _solve_2d(aa, bb[:, None])[:, 0], signature="(n,n),(n)->(n)")(a, b)
    return jnp.vectorize(_solve_2d, signature="(n,n),(n,k)->(n,k)")(a, b)


def inv(a):
    """``a⁻¹`` (batched over leading dimensions), by [`solve`][hypoidjax._linalg.solve]."""
    a = jnp.asarray(a)
    return solve(a, jnp.broadcast_to(jnp.eye(a.shape[-1], dtype=a.dtype), a.shape))
