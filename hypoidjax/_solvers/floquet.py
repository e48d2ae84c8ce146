"""Floquet stability of periodic solutions for any system (eqs 3.49-3.50).

The variational equation ``y' = A(t) y`` with ``y = [Δq, Δq']`` and

$$A(t) = \\begin{bmatrix} 0 & I \\\\ M^{-1} \\partial F/\\partial q & M^{-1} \\partial F/\\partial q' \\end{bmatrix}$$

is integrated over one period by the product of piecewise propagators on a uniform grid:
each step is the fourth-order Magnus propagator with two Gauss points,
``exp(h/2 (A1 + A2) - √3 h²/12 [A1, A2])``. The Jacobians of the force come from autodiff of
`force` along the harmonic solution. For a smooth vector field the monodromy matrix is
fourth-order accurate; the backlash makes ``∂F/∂q`` jump at contact changes, and the Gauss
sampling then converges at second order in the number of steps (checked in the tests).

!!! note
    The text drops the derivatives of the switching of c, g, λ between the flanks; so do we.
    Where asymmetric parameters make the vector field itself jump at a side switch, the
    exact monodromy would need a saltation matrix at each crossing; it is not included
    (the baseline cases are symmetric, where the field is continuous).
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Complex, Float

from .._fourier import basis, derivative_matrix
from .._system import AbstractSystem
from .hbm import HarmonicBalance


def _jacobian_matrix(system: AbstractSystem, t, q, v, omega):
    n = system.ndof
    dfdq, dfdv = jax.jacfwd(system.force, argnums=(1, 2))(t, q, v, omega)
    minv = jnp.linalg.inv(system.mass_matrix())
    top = jnp.concatenate([jnp.zeros((n, n)), jnp.eye(n)], axis=1)
    bottom = jnp.concatenate([minv @ dfdq, minv @ dfdv], axis=1)
    return jnp.concatenate([top, bottom], axis=0)


def expm_batch(a, order: int = 12):
    """Matrix exponentials of a stack ``(k, m, m)`` by scaling, Taylor(`order`), squaring.

    One scaling for the whole stack (the largest 1-norm brought below 1/2), so the truncation
    error is below ``0.5**13 / 13! ≈ 2e-14`` relative; much cheaper to compile than the
    order-switching Padé of `jax.scipy.linalg.expm`, and as accurate for the small Magnus
    exponents it is used for (tested against it).
    """
    norm = jnp.max(jnp.sum(jnp.abs(a), axis=-2))
    s = jnp.clip(jnp.ceil(jnp.log2(jnp.maximum(norm, 1e-300) / 0.5)), 0, 60).astype(int)
    b = a / (2.0**s)
    eye = jnp.broadcast_to(jnp.eye(a.shape[-1]), a.shape)
    out = eye
    for k in range(order, 0, -1):  # Horner: I + B/1 (I + B/2 (I + ...))
        out = eye + (b @ out) / k
    return jax.lax.fori_loop(0, s, lambda _, x: x @ x, out)


def _ordered_product(mats):
    """``mats[-1] @ ... @ mats[0]`` by pairwise reduction (log depth)."""
    n = mats.shape[0]
    size = 1 << int(np.ceil(np.log2(max(n, 1))))
    if size != n:
        eye = jnp.broadcast_to(jnp.eye(mats.shape[-1]), (size - n, *mats.shape[1:]))
        mats = jnp.concatenate([mats, eye], axis=0)
    while mats.shape[0] > 1:
        mats = mats[1::2] @ mats[0::2]
    return mats[0]


def monodromy(system: AbstractSystem, hb: HarmonicBalance, coeffs, omega, n_steps: int):
    """Monodromy matrix ``(2 ndof, 2 ndof)`` over the period ``2πν/Ω`` of the solution `coeffs`."""
    w = hb.fundamental(omega)
    period = hb.period(omega)
    h = period / n_steps
    g = np.sqrt(3.0) / 6.0
    nodes = (np.arange(n_steps)[:, None] + np.array([0.5 - g, 0.5 + g])[None, :]).ravel()
    t = jnp.asarray(nodes) * h
    # w t = 2πν/n_steps · node / ν · ... : the phase grid is independent of Ω.
    e = jnp.asarray(basis(nodes * (2 * np.pi / n_steps), hb.n_harmonics))
    q = e @ coeffs
    v = w * (e @ (jnp.asarray(derivative_matrix(hb.n_harmonics)) @ coeffs))
    a = jax.vmap(_jacobian_matrix, in_axes=(None, 0, 0, 0, None))(system, t, q, v, omega)
    a = a.reshape(n_steps, 2, *a.shape[1:])
    a1, a2 = a[:, 0], a[:, 1]
    comm = a1 @ a2 - a2 @ a1
    mag = 0.5 * h * (a1 + a2) - (np.sqrt(3.0) / 12.0) * h**2 * comm
    props = expm_batch(mag)
    return _ordered_product(props)


def sorted_multipliers(mono) -> Complex[Array, " m"]:
    """Eigenvalues of the monodromy matrix, largest modulus first."""
    mu = jnp.linalg.eigvals(mono)
    return mu[jnp.argsort(-jnp.abs(mu))]


class FloquetSolution(eqx.Module):
    """Monodromy matrix, Floquet multipliers (largest modulus first) and the stability flag."""

    monodromy: Float[Array, "m m"]
    multipliers: Complex[Array, " m"]
    stable: Bool[Array, ""]


@eqx.filter_jit
def floquet(
    system: AbstractSystem,
    hb: HarmonicBalance,
    coeffs,
    omega,
    *,
    n_steps: int | None = None,
    tol: float = 1e-6,
) -> FloquetSolution:
    """Floquet analysis of the periodic solution `coeffs` at Ω (any `ndof`).

    **Arguments:**

    - `system`, `hb`: the system and the discretisation the solution was computed with.
    - `coeffs`: ``(2R+1, ndof)`` coefficients; `omega`: Ω.
    - `n_steps`: propagator steps per period (default: `hb.n_samples`).
    - `tol`: stable if every multiplier has modulus ``<= 1 + tol``.
    """
    mono = monodromy(system, hb, jnp.asarray(coeffs, float), jnp.asarray(omega, float), n_steps or hb.n_samples)
    mu = sorted_multipliers(mono)
    return FloquetSolution(mono, mu, jnp.abs(mu[0]) <= 1 + tol)
