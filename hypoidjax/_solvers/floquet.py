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
    The text samples the variational equation on a uniform grid and drops the jumps of the
    vector field at the side switches. Here a system may declare `switch_functions(q)`
    (zero where the vector field kinks or jumps); the monodromy then splits each step at the
    crossing and applies the saltation matrix, which makes it exact to the Magnus order for
    piecewise-smooth systems (checked against finite differences of the exact flow map in
    ``studies/ch3_switch_points.py`` and the tests).
"""

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Complex, Float

from .._fourier import basis, derivative_matrix
from .._system import AbstractSystem
from .hbm import HarmonicBalance


def _force_jacobians(system: AbstractSystem, t, q, v, omega):
    """``(∂F/∂q, ∂F/∂q')`` at one instant.

    For a system with a linear structure, ``-K + B ∂g/∂z Bᵀ`` and ``-C + B ∂g/∂ż Bᵀ`` (the
    seam's promise), which needs the Jacobian of the few reduced forces only.
    """
    s = system.structure()
    if s is None:
        return jax.jacfwd(system.force, argnums=(1, 2))(t, q, v, omega)
    b = s.basis
    gz, gzd = jax.jacfwd(system.reduced_force, argnums=(1, 2))(t, b.T @ q, b.T @ v, omega)
    return -s.K + b @ gz @ b.T, -s.C + b @ gzd @ b.T


def _jacobian_matrix(system: AbstractSystem, t, q, v, omega):
    n = system.ndof
    dfdq, dfdv = _force_jacobians(system, t, q, v, omega)
    minv = jnp.linalg.inv(system.mass_matrix())
    top = jnp.concatenate([jnp.zeros((n, n)), jnp.eye(n)], axis=1)
    bottom = jnp.concatenate([minv @ dfdq, minv @ dfdv], axis=1)
    return jnp.concatenate([top, bottom], axis=0)


def expm_batch(a, order: int = 12):
    """Matrix exponentials of a stack ``(k, m, m)`` by scaling, Taylor(`order`), squaring.

    One scaling for the whole stack (the largest 1-norm brought below 1/2), so the truncation
    error is below ``0.5**13 / 13! ≈ 2e-14`` relative; much cheaper to compile than the
    order-switching Padé of `jax.scipy.linalg.expm`, and as accurate for the small Magnus
    exponents it is used for (tested against it). The polynomial is evaluated by
    Paterson-Stockmeyer (powers up to ``B^p``, ``p = ⌈√order⌉``, then Horner in ``B^p``): 5
    products for order 12 instead of Horner's 12, 1.7x faster on a stack of 128 28x28 matrices.
    """
    norm = jnp.max(jnp.sum(jnp.abs(a), axis=-2))
    s = jnp.clip(jnp.ceil(jnp.log2(jnp.maximum(norm, 1e-300) / 0.5)), 0, 60).astype(int)
    b = a / (2.0**s)
    eye = jnp.broadcast_to(jnp.eye(a.shape[-1]), a.shape)
    p = max(1, math.ceil(math.sqrt(order)))
    coef = [1.0 / math.factorial(k) for k in range(order + 1)]
    powers = [eye, b]
    for _ in range(p - 1):
        powers.append(powers[-1] @ b)

    def block(j):  # sum_i coef[p j + i] B^i, i < p
        return sum(coef[p * j + i] * powers[i] for i in range(p) if p * j + i <= order)

    q = order // p
    if order % p == 0:  # the top block is a multiple of I: no product for it
        out, start = block(q - 1) + coef[order] * powers[p], q - 2
    else:
        out, start = block(q), q - 1
    for j in range(start, -1, -1):
        out = block(j) + powers[p] @ out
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


def _magnus4(system, t0, h, coeffs, hb, omega):
    """Fourth-order Magnus exponents of the steps ``[t0, t0 + h]`` (arrays of steps)."""
    w = hb.fundamental(omega)
    g = np.sqrt(3.0) / 6.0
    t = t0[:, None] + h[:, None] * jnp.asarray([0.5 - g, 0.5 + g])[None, :]
    e = basis(w * t.ravel(), hb.n_harmonics)
    q = e @ coeffs
    v = w * (e @ (jnp.asarray(derivative_matrix(hb.n_harmonics)) @ coeffs))
    a = jax.vmap(_jacobian_matrix, in_axes=(None, 0, 0, 0, None))(system, t.ravel(), q, v, omega)
    a = a.reshape(t.shape[0], 2, *a.shape[1:])
    a1, a2 = a[:, 0], a[:, 1]
    comm = a1 @ a2 - a2 @ a1
    hh = h[:, None, None]
    return 0.5 * hh * (a1 + a2) - (np.sqrt(3.0) / 12.0) * hh**2 * comm


def _state(hb, coeffs, omega, t):
    w = hb.fundamental(omega)
    e = basis(w * t, hb.n_harmonics)
    return e @ coeffs, w * (e @ (jnp.asarray(derivative_matrix(hb.n_harmonics)) @ coeffs))


def monodromy(system: AbstractSystem, hb: HarmonicBalance, coeffs, omega, n_steps: int):
    """Monodromy matrix ``(2 ndof, 2 ndof)`` over the period ``2πν/Ω`` of the solution `coeffs`.

    For a system without switch functions: `n_steps` fourth-order Magnus steps. With
    switch functions (kinks and jumps of the vector field, e.g. contact and side changes):
    each step is split at the first switch crossing inside it (located by Newton on the
    harmonic solution), each part is a Magnus step of a smooth field, and the saltation
    matrix ``S = I + (f⁺ - f⁻) ∇gᵀ / (∇g · f⁻)`` is applied at the crossing; it is the
    identity at kinks, where the field is continuous. The variational equation is that of
    ``system.variational_model()`` (the sharp-switch model for a blended one).
    """
    vm = system.variational_model()
    period = hb.period(omega)
    h = period / n_steps
    t0 = jnp.arange(n_steps) * h
    if vm.switch_functions(jnp.zeros(vm.ndof)).shape[0] == 0:
        props = expm_batch(_magnus4(vm, t0, jnp.full(n_steps, h), coeffs, hb, omega))
        return _ordered_product(props)

    gfun = vm.switch_functions
    q_nodes, _ = _state(hb, coeffs, omega, jnp.arange(n_steps + 1) * h)
    gv = jax.vmap(gfun)(q_nodes)  # (n+1, nswitch)
    g0, g1 = gv[:-1], gv[1:]
    crosses = jnp.sign(g0) != jnp.sign(g1)
    frac = jnp.where(crosses, g0 / jnp.where(crosses, g0 - g1, 1.0), 2.0)
    k = jnp.argmin(frac, axis=1)
    theta = jnp.take_along_axis(frac, k[:, None], axis=1)[:, 0]
    has = theta <= 1.0
    theta = jnp.where(has, theta, 0.5)

    def refine(theta, _):
        tc = t0 + theta * h
        q, v = _state(hb, coeffs, omega, tc)
        gk = jnp.take_along_axis(jax.vmap(gfun)(q), k[:, None], axis=1)[:, 0]
        grad = jnp.take_along_axis(jax.vmap(jax.jacfwd(gfun))(q), k[:, None, None], axis=1)[:, 0]
        dg = jnp.sum(grad * v, axis=-1) * h
        step = jnp.where(has & (jnp.abs(dg) > 0), gk / jnp.where(jnp.abs(dg) > 0, dg, 1.0), 0.0)
        return jnp.clip(theta - step, 0.0, 1.0), None

    theta, _ = jax.lax.scan(refine, theta, None, length=3)
    ha, hb_ = theta * h, (1 - theta) * h
    p1 = expm_batch(_magnus4(vm, t0, ha, coeffs, hb, omega))
    p2 = expm_batch(_magnus4(vm, t0 + ha, hb_, coeffs, hb, omega))

    # Saltation at the crossings.
    tc = t0 + ha
    q, v = _state(hb, coeffs, omega, tc)
    grad = jnp.take_along_axis(jax.vmap(jax.jacfwd(gfun))(q), k[:, None, None], axis=1)[:, 0]
    side = jnp.sign(jnp.take_along_axis(g0, k[:, None], axis=1)[:, 0])
    nrm = grad / jnp.maximum(jnp.linalg.norm(grad, axis=-1, keepdims=True), 1e-300)
    eps = 1e-7
    y = jnp.concatenate([q, v], axis=-1)
    dy = jnp.concatenate([nrm, jnp.zeros_like(nrm)], axis=-1) * eps
    vf = jax.vmap(vm.vector_field, in_axes=(0, 0, None))
    f_before = vf(tc, y + side[:, None] * dy, omega)
    f_after = vf(tc, y - side[:, None] * dy, omega)
    dgdy = jnp.concatenate([grad, jnp.zeros_like(grad)], axis=-1)
    denom = jnp.sum(grad * v, axis=-1)
    denom = jnp.where(jnp.abs(denom) < 1e-12, jnp.where(denom < 0, -1e-12, 1e-12), denom)
    salt = jnp.eye(y.shape[-1]) + (f_after - f_before)[:, :, None] * dgdy[:, None, :] / denom[:, None, None]
    salt = jnp.where(has[:, None, None], salt, jnp.eye(y.shape[-1]))
    return _ordered_product(p2 @ salt @ p1)


def default_floquet_steps(hb: HarmonicBalance) -> int:
    """Default propagator steps per period: ``max(64, 4 R)``.

    With the steps split at the switch crossings the product converges at the Magnus order:
    on the ch3 baseline branch (R = 16) the largest multiplier is within 4e-7 of the
    1024-step value at 32 steps and 8e-9 at 64 (`benchmarks/bench_core.py` prints the check).
    """
    return max(64, 4 * hb.n_harmonics)


def sorted_multipliers(mono) -> Complex[Array, " m"]:
    """Eigenvalues of the monodromy matrix, largest modulus first."""
    mu = jnp.linalg.eigvals(mono)
    return mu[jnp.argsort(-jnp.abs(mu))]


def system_multipliers(system: AbstractSystem, mono) -> Complex[Array, " m"]:
    """Floquet multipliers without the 2k neutral ones of the rigid modes, largest modulus first.

    With Φ = `system.rigid_modes()` ``(ndof, k)``, ``U = span{[Φ; 0], [0; Φ]}`` (rigid
    displacement and velocity) and ``Q`` an orthonormal basis of ``U⊥``, the returned
    multipliers are the eigenvalues of ``Qᵀ mono Q``, shape ``(2 ndof - 2k,)``. They are exact
    when ``U`` is invariant under the monodromy (forces independent of the rigid coordinates
    and velocities, or damping along them proportional to the mass): ``mono`` is then block
    triangular in ``[U, Q]`` and the eigenvalues of the ``U`` block are the 2k neutral
    multipliers (1 for an undamped free rotation). For k = 0 this is `sorted_multipliers`.
    """
    phi = jnp.asarray(system.rigid_modes(), float)
    n, k = phi.shape
    if k == 0:
        return sorted_multipliers(mono)
    z = jnp.zeros_like(phi)
    u = jnp.concatenate([jnp.concatenate([phi, z], axis=1), jnp.concatenate([z, phi], axis=1)], axis=0)
    qfull, _ = jnp.linalg.qr(u, mode="complete")
    q = qfull[:, 2 * k :]
    return sorted_multipliers(q.T @ mono @ q)


@eqx.filter_jit
def _period_map(system: AbstractSystem, ys, omega, period, rtol):
    import diffrax as dfx

    term = dfx.ODETerm(lambda t, y, w: system.vector_field(t, y, w))

    def one(y):
        sol = dfx.diffeqsolve(
            term,
            dfx.Dopri8(),
            0.0,
            period,
            period / 200,
            y,
            args=omega,
            stepsize_controller=dfx.PIDController(rtol=rtol, atol=rtol),
            max_steps=200_000,
        )
        return sol.ys[-1]

    return jax.vmap(one)(ys)


def flow_monodromy(system: AbstractSystem, y0, omega, *, period=None, eps: float = 1e-6, rtol: float = 1e-11):
    """Monodromy by central differences of the period map, integrated with diffrax (Dopri8).

    An independent check of [`hypoidjax.monodromy`][]: it uses neither the harmonic solution
    nor the variational equation, so every kink and jump of the flow (saltation) is in it.
    Its accuracy is limited by how periodic the orbit through `y0` is (e.g. the truncation of
    a harmonic-balance solution) and by `eps`.

    **Arguments:** `y0` the state ``[q, q']`` at t = 0 on the orbit; `omega` Ω; `period`
    the orbit's period (default ``system.period(omega)``); `eps` the difference step;
    `rtol` the integration tolerance (rtol = atol).
    """
    y0 = jnp.asarray(y0, float)
    omega = jnp.asarray(omega, float)
    period = system.period(omega) if period is None else jnp.asarray(period, float)
    m = y0.shape[0]
    e = jnp.eye(m)
    out = _period_map(system, jnp.concatenate([y0 + eps * e, y0 - eps * e]), omega, period, rtol)
    return ((out[:m] - out[m:]) / (2 * eps)).T


class FloquetSolution(eqx.Module):
    """Monodromy matrix, Floquet multipliers (largest modulus first) and the stability flag.

    The multipliers leave out the neutral ones of the system's rigid modes
    ([`hypoidjax._solvers.floquet.system_multipliers`][]): shape ``(2 ndof - 2k,)``.
    """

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
    - `coeffs`: ``(2R+1, ndof)`` coefficients of every DOF (`hb.full_coeffs` for a condensed
      discretisation); `omega`: Ω.
    - `n_steps`: propagator steps per period (default: `default_floquet_steps(hb)`).
    - `tol`: stable if every multiplier has modulus ``<= 1 + tol``.
    """
    system = system.frozen()
    mono = monodromy(
        system, hb, jnp.asarray(coeffs, float), jnp.asarray(omega, float), n_steps or default_floquet_steps(hb)
    )
    mu = system_multipliers(system, mono)
    return FloquetSolution(mono, mu, jnp.abs(mu[0]) <= 1 + tol)
