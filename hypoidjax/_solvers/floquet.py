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
    vector field at the side switches. Here a system may declare `switch_functions(t, q, omega)`
    (zero where the vector field kinks or jumps); the monodromy then cuts the steps at every
    crossing and applies the saltation matrix, which makes it exact to the Magnus order for
    piecewise-smooth systems (checked against finite differences of the exact flow map in
    ``studies/ch3_switch_points.py`` and the tests).

A system whose Jacobian is constant between its switches (`jacobian_piecewise_constant()`)
skips the stepping: each interval between two crossings is one exact exponential.
"""

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Complex, Float, Int

from .. import _linalg
from .._fourier import basis, derivative_matrix
from .._system import AbstractSystem
from .._validation import check_frequency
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


def _jacobian_matrix(system: AbstractSystem, t, q, v, omega, minv=None):
    """The state matrix ``A(t)`` at one instant; `minv` = ``M⁻¹`` if the caller has it."""
    n = system.ndof
    dfdq, dfdv = _force_jacobians(system, t, q, v, omega)
    minv = jnp.linalg.inv(system.mass_matrix()) if minv is None else minv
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


def _magnus4(system, t0, h, coeffs, hb, omega, grid: int | None = None, standard=None):
    """Fourth-order Magnus exponents of the steps ``[t0, t0 + h]`` (arrays of steps).

    With `grid` (a static count of equal steps per period), intervals that are steps of that
    grid (all of them when `standard` is None, else where `standard` is True) take the
    solution at their Gauss points from a constant basis; only the others evaluate the
    trigonometric basis (`_gauss_states`).
    """
    t = t0[:, None] + h[:, None] * jnp.asarray(_GAUSS)[None, :]
    q, v = _gauss_states(hb, coeffs, omega, t, grid, standard)
    a = jax.vmap(_jacobian_matrix, in_axes=(None, 0, 0, 0, None))(system, t.ravel(), q, v, omega)
    a = a.reshape(t.shape[0], 2, *a.shape[1:])
    a1, a2 = a[:, 0], a[:, 1]
    comm = a1 @ a2 - a2 @ a1
    hh = h[:, None, None]
    return 0.5 * hh * (a1 + a2) - (np.sqrt(3.0) / 12.0) * hh**2 * comm


def _gauss_states(hb, coeffs, omega, t, grid, standard):
    """``(q, q')`` ``(2 k, ndof)`` at the Gauss instants `t` ``(k, 2)`` of k intervals.

    Without `grid`, by the trigonometric basis at every instant. With it, the Gauss points of
    the `grid` equal steps of the period are constant phases (one constant basis, no
    trigonometry); the intervals that are not grid steps (``~standard``: those cut at a switch
    crossing, a few per period) are evaluated by the trigonometric basis, 8 at a time
    (`_in_chunks`). The trigonometric basis is most of a monodromy's cost otherwise.
    """
    if grid is None:
        return _state(hb, coeffs, omega, t.ravel())
    phases = 2 * np.pi * (np.arange(grid)[:, None] + np.asarray(_GAUSS)[None, :]) / grid
    qg, vg = _state_at_phases(hb, coeffs, omega, phases.ravel())
    if standard is None:
        return qg, vg
    k, nd = t.shape[0], qg.shape[-1]
    j = jnp.clip(jnp.round(t[:, 0] / (hb.period(omega) / grid) - _GAUSS[0]).astype(int), 0, grid - 1)
    qg, vg = qg.reshape(grid, 2, nd)[j], vg.reshape(grid, 2, nd)[j]
    # Zero-width intervals (the padding at T) have a zero exponent whatever the state.
    cut = ~standard & (t[:, 1] > t[:, 0])

    def exact(r):
        qi, vi = _state(hb, coeffs, omega, t[r].ravel())
        return qi.reshape(-1, 2, nd), vi.reshape(-1, 2, nd)

    q, v = _set_rows(cut, exact, (qg, vg))
    return q.reshape(2 * k, nd), v.reshape(2 * k, nd)


def _set_rows(mask, values_at, out):
    """`out` (arrays with leading axis n) with the rows where `mask` ``(n,)`` holds replaced by
    ``values_at(rows)``, computed for 8 rows at a time (`_in_chunks`): for the few rows that
    need an expensive evaluation (the trigonometric basis) among many that do not."""
    n = mask.shape[0]
    (rows,) = jnp.nonzero(mask, size=n, fill_value=n)

    def update(out, i):
        r = jnp.where(i < n, rows[jnp.minimum(i, n - 1)], n)  # past the rows (or the end): dropped
        vals = values_at(jnp.minimum(r, n - 1))
        return jax.tree.map(lambda o, x: o.at[r].set(x, mode="drop"), out, vals)

    return _in_chunks(jnp.sum(mask), n, update, out)


def _state(hb, coeffs, omega, t):
    """``(q, q')`` of the harmonic solution at the instants `t`."""
    return _state_at_phases(hb, coeffs, omega, hb.fundamental(omega) * t)


def _state_at_phases(hb, coeffs, omega, phase):
    """``(q, q')`` at the phases ``w t`` (a NumPy `phase` gives a constant basis, no trigonometry)."""
    e = basis(phase, hb.n_harmonics)
    return e @ coeffs, hb.fundamental(omega) * (e @ (jnp.asarray(derivative_matrix(hb.n_harmonics)) @ coeffs))


class _LowRank(eqx.Module):
    """The variational equation of a `structure()` in its spectrum's real block eigenbasis.

    ``A(t) = A_g + [0; M⁻¹B_a] J(t) [B_aᵀ 0; 0 B_aᵀ]`` with ``B_a = [B, u]`` and
    ``J(t) = [[∂g/∂z, 0, ∂g/∂ż, 0], [0, ω_g² I, 0, 0]]`` (the reduced force's Jacobians and the
    grounding of the rigid modes given back). The basis is ``X T``: for each conjugate pair of
    eigenvectors ``x, x̄`` the columns ``Re x, Im x`` (a real eigenvector as it is), so every
    factor is real and a function ``f`` of ``λ`` with ``f(λ̄) = conj f(λ)`` (``e^{λh}``, the
    collocation weights) acts as 2x2 blocks ``[[Re f, Im f], [-Im f, Re f]]``:
    ``(T⁻¹ diag(f) T) a = Re f ∘ a + Im f ∘ a[pair]`` (`_block_left`). Real arithmetic
    accumulates the monodromy 4-6x faster than the complex eigenbasis on this CPU
    (`benchmarks/bench_floquet_basis.py`).
    """

    lam: Complex[Array, " n2"]
    x: Float[Array, "n2 n2"]  # X T
    xinv: Float[Array, "n2 n2"]  # T⁻¹ X⁻¹
    u_in: Float[Array, "n2 ma"]  # T⁻¹ X⁻¹ [0; M⁻¹ B_a]
    v_q: Float[Array, "ma n2"]  # B_aᵀ X[:ndof] T
    v_v: Float[Array, "ma n2"]  # B_aᵀ X[ndof:] T
    pair: Int[Array, " n2"]  # the index of each eigenvalue's conjugate (itself if real)
    ground: Float[Array, ""]  # ω_g²


def _real_columns(lam, a):
    """``a T`` for complex columns ``a (.., 2n)`` in eigenvalue order: ``Re`` for ``Im λ ≥ 0``, ``-Im`` below."""
    return jnp.where(lam.imag < 0, -a.imag, a.real)


def _real_rows(lam, a):
    """``T⁻¹ a`` for complex rows ``a (2n, ..)``: ``2 Re`` for ``Im λ > 0``, ``2 Im`` below, ``Re`` if real."""
    w = lam[(...,) + (None,) * (a.ndim - 1)]
    return jnp.where(w.imag > 0, 2 * a.real, jnp.where(w.imag < 0, 2 * a.imag, a.real))


def _block_left(spec: "_LowRank", f, a):
    """``(T⁻¹ diag(f) T) a`` for `f` ``(..., 2n)`` and `a` ``(..., 2n, c)``: ``Re f ∘ a + Im f ∘ a[pair]``."""
    return f.real[..., None] * a + f.imag[..., None] * a[..., spec.pair, :]


def _block_right(spec: "_LowRank", f, a):
    """``a (T⁻¹ diag(f) T)`` for `a`, `f` ``(..., 2n)``: ``(a Bd)_k = a_k Re f_k + (a Im f)_{pair(k)}``."""
    return a * f.real + jnp.take(a * f.imag, spec.pair, axis=-1)


def _low_rank(vm) -> _LowRank:
    s = vm.structure().with_spectrum()
    spec = s.spectrum
    n = vm.ndof
    lam = spec.lam
    b = jnp.concatenate([s.basis, spec.ground_modes], axis=1).astype(spec.x.dtype)
    pair = jnp.argmin(jnp.abs(lam[None, :] - jnp.conj(lam)[:, None]), axis=1)
    return _LowRank(
        lam,
        _real_columns(lam, spec.x),
        _real_rows(lam, spec.xinv),
        _real_rows(lam, spec.win @ b),
        _real_columns(lam, b.T @ spec.x[:n]),
        _real_columns(lam, b.T @ spec.x[n:]),
        pair,
        spec.ground,
    )


_GAUSS = (0.5 - math.sqrt(3.0) / 6.0, 0.5 + math.sqrt(3.0) / 6.0)

#: Collocation stages of the structured monodromy on each interval: the steps of a period
#: without crossings, the half-steps of one with crossings. Three against two (on the
#: half-steps throughout, as before): the coupled driveline (36 DOF, 50-500 Hz, 64 steps, no
#: contact loss) errs by 5.0e-9 at worst against 1024 steps instead of 8.9e-9, its monodromy
#: in 0.79-0.84x the time (branch Floquet, 308 points, 0.40 -> 0.36 s); the light Table 5.1
#: rotor, whose exact piecewise-constant path checks it, by 1.2e-5 instead of 4.9e-4 at its
#: impacting 23 Hz resonance (8e-10 instead of 8e-7 at 94 Hz); the heavy rotor's branch (700
#: points) took 0.535-0.611 s warm against 0.501-0.525 s (two alternating process pairs).
STRUCTURED_STAGES = 3


def _gauss_nodes(stages: int) -> np.ndarray:
    """The `stages` Gauss-Legendre nodes on ``[0, 1]`` (`_GAUSS` for two, as the Magnus steps use)."""
    if stages == 2:
        return np.asarray(_GAUSS)
    return 0.5 * (np.polynomial.legendre.leggauss(stages)[0] + 1.0)


def _lagrange_coefficients(nodes: np.ndarray) -> np.ndarray:
    """``P (s, s)`` with ``ℓ_j(σ) = Σ_m P[j, m] σᵐ`` the Lagrange polynomials through `nodes`."""
    return np.linalg.inv(np.vander(nodes, increasing=True)).T


def _phi_functions(w, count: int):
    """``φ_k(w) = Σᵢ wⁱ/(i + k)!`` for ``k = 0..count`` (any shape; ``φ₀ = eʷ``). For ``|w| < 1``
    the Taylor series of ``φ_count`` (20 terms: below 10⁻¹⁷) and ``φ_k = 1/k! + w φ_{k+1}`` down
    from it; else ``φ_{k+1} = (φ_k - 1/k!)/w`` up from ``eʷ`` (its cancellation is worst at
    ``|w| = 1``; the tests check the weights to 1e-13 there)."""
    small = jnp.abs(w) < 1.0
    ws = jnp.where(small, 2.0, w)  # the upward branch's divisor, never 0 or near it
    e = jnp.exp(w)
    up, rec = [], e
    for k in range(count):
        rec = (rec - 1.0 / math.factorial(k)) / ws
        up.append(rec)
    t = jnp.zeros_like(w)
    for i in range(19, -1, -1):
        t = 1.0 / math.factorial(i + count) + w * t
    down = [t]
    for k in range(count - 1, 0, -1):
        down.insert(0, 1.0 / math.factorial(k) + w * down[0])
    return [e] + [jnp.where(small, d, u) for d, u in zip(down, up)]


def _stage_weights(z, stages: int = 2):
    """Exponential Gauss-collocation weights for ``z = λh`` (any shape): ``(e^z, e^{c_i z}, a_ij, b_j)``.

    ``a_ij = ∫₀^{c_i} e^{z(c_i-σ)} ℓ_j(σ) dσ``, ``b_j = ∫₀¹ e^{z(1-σ)} ℓ_j(σ) dσ`` with the
    Lagrange polynomials ``ℓ_j`` through the `stages` Gauss nodes ``c_i``, from
    ``∫₀^c e^{z(c-σ)} σᵐ dσ = m! c^{m+1} φ_{m+1}(cz)``. Two stages: order 4; three: order 6.
    """
    nodes = _gauss_nodes(stages)
    p = _lagrange_coefficients(nodes)

    def at(c):  # (e^{cz}, ∫₀^c e^{z(c-σ)} ℓ_j(σ) dσ for every j)
        phi = _phi_functions(c * z, stages)
        mono = [math.factorial(m) * c ** (m + 1) * phi[m + 1] for m in range(stages)]
        return phi[0], tuple(sum(p[j, m] * mono[m] for m in range(stages)) for j in range(stages))

    ec, a = zip(*(at(c) for c in nodes))
    e, b = at(1.0)
    return e, ec, a, b


def _reduced_jacobians(vm, spec: _LowRank, t, q, v, omega):
    """Row factors ``Ĵ(t) = J_q V_q + J_v V_v`` ``(k, ma, 2 ndof)`` at the instants `t` ``(k,)``."""
    b = vm.structure().basis
    gz, gzd = jax.vmap(jax.jacfwd(vm.reduced_force, argnums=(1, 2)), in_axes=(0, 0, 0, None))(t, q @ b, v @ b, omega)
    m, ma = b.shape[1], spec.v_q.shape[0]
    jq = jnp.zeros((t.shape[0], ma, ma)).at[:, :m, :m].set(gz)
    jq = jq.at[:, m:, m:].set(spec.ground * jnp.eye(ma - m))
    jv = jnp.zeros((t.shape[0], ma, ma)).at[:, :m, :m].set(gzd)
    return jq @ spec.v_q + jv @ spec.v_v


def _collocation_factors(vm, spec: _LowRank, hb, coeffs, omega, t0, h, weights=None, stages: int = 2):
    """Propagators of the steps ``[t0, t0 + h]`` in the eigenbasis: ``diag(d) + L R`` (arrays of steps).

    Exponential Gauss collocation with `stages` stages: ``A₀`` exactly (the diagonal
    ``e^{λh}``), the low-rank time-varying part ``U J(t) V`` collocated at the Gauss nodes;
    order ``2 stages`` in ``h`` for a smooth ``J`` (two: the order of the Magnus steps it
    replaces, checked in the tests). `weights`: `_stage_weights` of ``λh`` if known (default:
    computed; their count of stages wins). Returns ``d (k, 2n)``, ``L (k, 2n, s ma)``,
    ``R (k, s ma, 2n)``.
    """
    ez, ec, a, bw = _stage_weights(h[:, None] * spec.lam[None, :], stages) if weights is None else weights
    nodes = _gauss_nodes(len(ec))
    ns = len(nodes)
    tn = t0[:, None] + h[:, None] * jnp.asarray(nodes)[None, :]  # (k, s)
    q, v = _state(hb, coeffs, omega, tn.ravel())
    jr = _reduced_jacobians(vm, spec, tn.ravel(), q, v, omega)
    jr = jr.reshape(t0.shape[0], ns, *jr.shape[1:])  # (k, s, ma, 2n)
    hh = h[:, None, None]
    uin = spec.u_in[None]
    blocks = [[hh * (jr[:, i] @ _block_left(spec, a[i][j], uin)) for j in range(ns)] for i in range(ns)]
    ma = spec.u_in.shape[1]
    s = jnp.eye(ns * ma) - jnp.block(blocks)
    r0 = jnp.concatenate([_block_right(spec, ec[i][:, None, :], jr[:, i]) for i in range(ns)], axis=1)
    left = jnp.concatenate([_block_left(spec, bw[j], uin) for j in range(ns)], axis=2) * hh
    sinv = _linalg.inv(s)  # (k, s ma, s ma): cheaper than eliminating with the 2n columns of r0
    return ez, left, sinv @ r0


def _structured_monodromy(vm, hb, coeffs, omega, n_steps, stages: int = STRUCTURED_STAGES):
    """`monodromy` for a system with a `structure()`: exponential collocation in A₀'s eigenbasis.

    A period that crosses no switch is the `n_steps` steps; a period with crossings is the
    ``2 n_steps`` half-steps cut at the crossings, with their saltations, as on the general
    path (`_switch_intervals`). Each propagator is ``diag(e^{λh}) + L R`` of rank
    ``stages · ma`` (``ma`` = reduced coordinates + rigid modes) and the monodromy is
    accumulated by low-rank updates, ``O(n² ma)`` per interval instead of the ``O(n³)``
    exponentials and products of dense ``2n x 2n`` matrices. Three stages: order 6 for a smooth
    field, and where the collocated Jacobian is large (contact lost: the mesh's reference
    stiffness taken out again) over many radians of the linear part per step (the rotor's mesh
    mode at a 23 Hz mesh frequency), the half-steps are what keeps the error small (see
    `STRUCTURED_STAGES`).
    """
    spec = _low_rank(vm)
    period = hb.period(omega)
    h = period / n_steps
    if n_switches(vm) == 0:
        t0, width = jnp.arange(n_steps) * h, jnp.full(n_steps, h)
        weights = _interval_weights(spec.lam, width, jnp.ones(n_steps, bool), h, 0, stages)
        return _accumulate(spec, _collocation_factors(vm, spec, hb, coeffs, omega, t0, width, weights))

    def propagate(start, width, standard, saltation):
        # the full steps, or the half-steps with the intervals cut at crossings (their own weights)
        step, few = (h, 0) if saltation is None else (0.5 * h, 2 * _crossing_cap(n_steps))
        weights = _interval_weights(spec.lam, width, standard, step, few, stages)
        factors = _collocation_factors(vm, spec, hb, coeffs, omega, start, width, weights)
        if saltation is not None:
            a, b = saltation
            sl = (spec.xinv @ a.T).T  # (k, 2n): X⁻¹ Δf / denominator
            sr = b @ spec.x  # (k, 2n): ∇gᵀ X
            factors = _fold_saltation(spec, *factors, sl, sr)
        # Two intervals per scan step: half the sequential steps.
        return _accumulate(spec, _two_by_two(spec, factors))

    return _stepped(vm, hb, coeffs, omega, n_steps, propagate, smooth_per_step=1)


def _accumulate(spec: _LowRank, factors):
    """The monodromy from the steps' ``(d, L, R)``: ``X (Π diag(d) + L R) X⁻¹``, by low-rank updates."""

    def step(acc, f):
        d, l, r = f
        return _block_left(spec, d, acc) + l @ (r @ acc), None

    acc, _ = jax.lax.scan(step, jnp.eye(spec.lam.shape[0], dtype=spec.x.dtype), factors)
    return spec.x @ acc @ spec.xinv


def _fold_saltation(spec, d, l, r, a, b):
    """``(I + a bᵀ)(D + L R) = D + [L + a (bᵀL), a] [R; (b D)ᵀ]`` for arrays of intervals."""
    bl = jnp.einsum("kj,kjr->kr", b, l)
    left = jnp.concatenate([l + a[:, :, None] * bl[:, None, :], a[:, :, None]], axis=2)
    return d, left, jnp.concatenate([r, _block_right(spec, d, b)[:, None, :]], axis=1)


def _two_by_two(spec, f):
    """Products of consecutive factors ``(D₂ + L₂R₂)(D₁ + L₁R₁) = D₂D₁ + [D₂L₁ + L₂(R₂L₁), L₂] [R₁; R₂D₁]``
    (an odd count gets an identity factor appended)."""
    d, l, r = f
    if d.shape[0] % 2:
        d, l, r = (
            jnp.concatenate([d, jnp.ones_like(d[:1])]),
            jnp.concatenate([l, 0 * l[:1]]),
            jnp.concatenate([r, 0 * r[:1]]),
        )
    d1, l1, r1, d2, l2, r2 = d[0::2], l[0::2], r[0::2], d[1::2], l[1::2], r[1::2]
    left = jnp.concatenate([_block_left(spec, d2, l1) + l2 @ (r2 @ l1), l2], axis=2)
    return d2 * d1, left, jnp.concatenate([r1, _block_right(spec, d1[:, None, :], r2)], axis=1)


def _computed_once(tree):
    """`tree`'s arrays, materialised before they are broadcast.

    XLA on the CPU fuses an elementwise producer into every consumer that reads it, so the
    weights of ``λ h/2``, broadcast over the ``2 n_steps`` intervals, were evaluated once per
    interval: the 36-DOF driveline's monodromy took 4.0 ms, 0.88 ms with the weights computed
    once (bit for bit the same matrix). A product with the identity is not fused, and is exact
    for finite values (an infinite weight, from an exploding exponential, makes the row NaN).
    """
    return jax.tree.map(lambda x: x @ jnp.eye(x.shape[-1], dtype=x.dtype), tree)


def _interval_weights(lam, width, standard, step, few, stages: int = 2):
    """`_stage_weights` (with `stages`) of every interval: one set for the grid intervals
    (`standard`, of width `step`) and one for the empty ones (the padding at ``T``),
    broadcast; those of the others computed 8 at a time, as many as there are (`_set_rows`:
    one pass for up to four crossings a period). `few` 0: every interval is a grid interval."""
    n = width.shape[0]
    base = _computed_once(_stage_weights(step * lam, stages))
    out = jax.tree.map(lambda b: jnp.broadcast_to(b, (n, *b.shape)), base)
    if few == 0:
        return out
    empty = _computed_once(_stage_weights(0.0 * lam, stages))
    out = jax.tree.map(lambda o, e: jnp.where((width == 0)[:, None], e, o), out, empty)
    other = ~standard & (width > 0)
    return _set_rows(other, lambda r: _stage_weights(width[r][:, None] * lam[None], stages), out)


def n_switches(system) -> int:
    """How many switch functions `system` declares (a static shape)."""
    zero = jnp.zeros(())
    return jax.eval_shape(system.switch_functions, zero, jnp.zeros(system.ndof), zero).shape[0]


def _crossing_cap(n_steps: int) -> int:
    """Switch crossings per period that the stepped paths resolve: ``max(8, n_steps / 2)``
    (the pair's double-sided impact crosses its four switches 8 times a period; period-4 such
    orbits 32 times, at 64 steps)."""
    return min(n_steps, max(8, n_steps // 2))


def _stepped(vm, hb, coeffs, omega, n_steps, propagate, smooth_per_step: int = 2):
    """`propagate(start, width, standard, saltation)` over the intervals of one period.

    A period without a switch crossing (say a rotor that never loses contact) is the
    ``smooth_per_step · n_steps`` equal intervals alone (half-steps by default), with
    `saltation` None; a period with crossings is the ``2 n_steps`` half-steps cut at the
    crossings too, with `saltation` ``(a, b)`` (`_switch_intervals`). An XLA conditional: one branch
    runs. NaN where the period has more crossings than `_crossing_cap` (not resolved).
    """
    crossings = _all_switch_crossings(vm, hb, coeffs, omega, n_steps)
    _, _, valid, _, overflow = crossings
    h = hb.period(omega) / n_steps
    overflow = overflow | (jnp.sum(valid) > _crossing_cap(n_steps))

    def smooth():
        n2, w = smooth_per_step * n_steps, h / smooth_per_step
        return propagate(jnp.arange(n2) * w, jnp.full(n2, w), jnp.ones(n2, bool), None)

    def switched():
        return propagate(*_switch_intervals(vm, hb, coeffs, omega, n_steps, crossings))

    out = jax.lax.cond(jnp.any(valid), switched, smooth)
    return jnp.where(overflow, jnp.nan, out)


def _switch_intervals(vm, hb, coeffs, omega, n_steps, crossings):
    """The period cut at every half-step node and at every switch crossing, in time order.

    The ``2 n_steps`` half-steps of width ``h/2`` (``h = T / n_steps``) merged with the crossing
    times of `_all_switch_crossings` (all of them, also two in one step, as at grazing),
    padded at ``T``: ``2 n_steps + cap`` intervals with ``cap = _crossing_cap(n_steps)``.
    `crossings`: the result of `_all_switch_crossings`. Returns ``(start, width, standard,
    (a, b))``: `standard` where both ends are grid nodes (width exactly ``h/2``); ``(a, b)`` the
    rank-one saltation ``I + a bᵀ`` at each interval's end (zero where the end is not a
    crossing, and at kinks).
    """
    period = hb.period(omega)
    h = period / n_steps
    cap = _crossing_cap(n_steps)
    tc, k, valid, g0 = (x[:cap] for x in crossings[:4])
    ngrid = 2 * n_steps + 1
    grid = jnp.arange(ngrid) * (0.5 * h)
    # Both sorted (the crossings in time order, valid first): merged by their ranks, a grid node
    # before a crossing at the same time.
    t, on_grid, at = _merge_sorted(grid, jnp.where(valid, jnp.minimum(tc, period), period))
    standard = on_grid[:-1] & on_grid[1:]
    width = jnp.where(standard, 0.5 * h, t[1:] - t[:-1])
    ends = at - 1  # the interval that ends at each crossing
    return t[:-1], width, standard, _saltations(vm, hb, coeffs, omega, (tc, k, valid, g0), ends, ngrid - 1 + cap)


def _merge_sorted(a, b):
    """The sorted union of the sorted 1-D arrays `a` and `b` (an entry of `a` before an equal one
    of `b`), whether each entry comes from `a`, and where `b`'s entries went: from the ranks
    (one fused comparison of every pair and a scatter: 2.8 µs for the 129 + 32 nodes of a
    64-step period, where XLA's CPU sort took 10 µs, and its inverse permutation more)."""
    at_a = jnp.arange(a.shape[0]) + jnp.sum(b[None, :] < a[:, None], axis=1)
    at_b = jnp.arange(b.shape[0]) + jnp.sum(a[None, :] <= b[:, None], axis=1)
    n = a.shape[0] + b.shape[0]
    merged = jnp.zeros(n, a.dtype).at[at_a].set(a, unique_indices=True).at[at_b].set(b, unique_indices=True)
    from_a = jnp.zeros(n, bool).at[at_a].set(True, unique_indices=True)
    return merged, from_a, at_b


def _argsort_small(x):
    """``jnp.argsort(x, stable=True)`` of a short 1-D `x`, NaN taken as +inf (after the finite
    entries, among the +inf in index order), from the ranks: one fused comparison of every
    pair and a scatter (1.5 µs for 64 entries, where XLA's CPU sort takes 3.6 µs)."""
    i = jnp.arange(x.shape[0])
    v = jnp.where(jnp.isnan(x), jnp.inf, x)
    before = (v[None, :] < v[:, None]) | ((v[None, :] == v[:, None]) & (i[None, :] < i[:, None]))
    return jnp.zeros_like(i).at[jnp.sum(before, axis=1)].set(i, unique_indices=True)


def _own(values, k):
    """``values[i, k[i]]``: each row's entry of its own switch."""
    return jnp.take_along_axis(values, k[:, None], axis=1)[:, 0]


def _in_chunks(count, n, update, state, size: int = 8):
    """`update(state, idx)` over the first `count` of `n` entries, `size` at a time: a loop of
    ``ceil(count / size)`` passes (none for ``count = 0``; one in the usual case of a few
    crossings), so `update` is traced once whatever the count. ``idx`` runs past the first
    `count` entries to a multiple of `size`, and past `n` when `size` does not divide it:
    `update` ignores the entries it does not need and drops those past `n` (scatter with
    ``mode="drop"``)."""
    size = min(size, n)
    passes = (count + size - 1) // size
    return jax.lax.fori_loop(0, passes, lambda c, st: update(st, c * size + jnp.arange(size)), state)


def _saltations(vm, hb, coeffs, omega, crossings, rows, n_rows):
    """The rank-one saltations ``(a, b)`` ``(n_rows, 2 ndof)`` of the crossings ``(tc, k, valid,
    g0)`` (time order, valid first), crossing i's in row ``rows[i]``, zero elsewhere; computed
    `_in_chunks`, only for the chunks that hold crossings."""
    tc, k, valid, g0 = crossings
    salted, at, n = _salted(tc, valid, hb.period(omega)), jnp.where(valid, tc, 0.0), rows.shape[0]
    zeros = jnp.zeros((n_rows, 2 * vm.ndof))

    def update(ab, i):
        a, b = _saltation_rank_one(vm, hb, coeffs, omega, at[i], k[i], salted[i], g0[i])
        j = jnp.where(i < n, rows[jnp.minimum(i, n - 1)], n_rows)  # past the end: dropped
        return ab[0].at[j].set(a, mode="drop"), ab[1].at[j].set(b, mode="drop")

    return _in_chunks(jnp.sum(valid), n, update, (zeros, zeros))


def _salted(tc, valid, period):
    """The crossings (sorted `tc`) that carry a saltation. One at the same instant as the one
    before it (two switch functions vanishing together, as the pair's contact edge and side
    switch at x̃ = -1) crosses the same surface: its jump, measured across the surface, is
    already in the first one's saltation."""
    before = jnp.concatenate([jnp.full(1, -jnp.inf), tc[:-1]])
    return valid & (tc - before > 1e-9 * period)


def _saltation_rank_one(vm, hb, coeffs, omega, tc, k, has, g_before):
    """Saltation matrices ``S = I + a bᵀ`` at the crossings `tc`: ``a = (f⁺ - f⁻)/(∇g · f⁻ + ∂g/∂t)``,
    ``b = ∇g`` (gradient in the state). `k`: which switch crosses; `g_before`: its value before
    the crossing (the side it leaves).

    Both zero where a step has no crossing (``S = I``); at kinks ``f⁺ = f⁻`` and ``S = I``.
    """
    gfun = lambda t, q: vm.switch_functions(t, q, omega)
    q, v = _state(hb, coeffs, omega, tc)
    grad = jnp.take_along_axis(jax.vmap(jax.jacfwd(gfun, argnums=1))(tc, q), k[:, None, None], axis=1)[:, 0]
    g_t = _own(jax.vmap(jax.jacfwd(gfun, argnums=0))(tc, q), k)
    side = jnp.sign(g_before)
    nrm = grad / jnp.maximum(jnp.linalg.norm(grad, axis=-1, keepdims=True), 1e-300)
    eps = 1e-7
    y = jnp.concatenate([q, v], axis=-1)
    dy = jnp.concatenate([nrm, jnp.zeros_like(nrm)], axis=-1) * eps
    # f(y - s dy) - f(y + s dy) = jump + s (J⁺ + J⁻) dy (+ O(s²) if curved), at s = 1 and 2;
    # the four fields in one vmapped evaluation (one copy of the force in the program: four
    # copies were 900 of the monodromy's 3.9k lines of HLO on the pair).
    offsets = jnp.asarray([1.0, -1.0, 2.0, -2.0])[:, None, None] * (side[:, None] * dy)[None]
    vf = jax.vmap(jax.vmap(vm.vector_field, in_axes=(0, 0, None)), in_axes=(None, 0, None))
    f = vf(tc, y[None] - offsets, omega)
    # Richardson: the jump without the field's own change over the offsets, which a crossing
    # slow in g (near grazing, a small denominator below) would otherwise amplify.
    jump = 2 * (f[0] - f[1]) - (f[2] - f[3])
    dgdy = jnp.concatenate([grad, jnp.zeros_like(grad)], axis=-1)
    denom = jnp.sum(grad * v, axis=-1) + g_t
    denom = jnp.where(jnp.abs(denom) < 1e-12, jnp.where(denom < 0, -1e-12, 1e-12), denom)
    a = jnp.where(has[:, None], jump / denom[:, None], 0.0)
    return a, jnp.where(has[:, None], dgdy, 0.0)


def _dense_monodromy(vm, hb, coeffs, omega, n_steps):
    """`monodromy` for any system: dense fourth-order Magnus propagators."""
    period = hb.period(omega)
    h = period / n_steps
    t0 = jnp.arange(n_steps) * h
    if n_switches(vm) == 0:
        props = expm_batch(_magnus4(vm, t0, jnp.full(n_steps, h), coeffs, hb, omega, n_steps))
        return _ordered_product(props)

    def propagate(start, width, standard, saltation):
        # The smooth period's half-steps are all grid steps, in order: no trigonometry.
        std = None if saltation is None else standard
        props = expm_batch(_magnus4(vm, start, width, coeffs, hb, omega, 2 * n_steps, std))
        if saltation is not None:
            a, b = saltation
            props = props + a[:, :, None] * (b[:, None, :] @ props)  # (I + a bᵀ) P
        return _ordered_product(props)

    return _stepped(vm, hb, coeffs, omega, n_steps, propagate)


#: A crossing's Newton refinement stops once its updates are below this fraction of its
#: sub-step (quadratic convergence: the next update would be at rounding level).
_CROSSING_STEP_TOL = 1e-12


def _all_switch_crossings(vm, hb, coeffs, omega, n_steps: int):
    """Every sign change of every switch function over the period, in time order.

    The grid of `n_steps` steps ``h = T / n_steps`` gets one more node inside each step: where a switch
    function has an extremum there (from the Hermite cubic through its values and rates at the
    step's ends) that may reach the other side of zero, else the middle. A switch that grazes
    within a step, leaving and re-entering between two grid nodes (as at the onset of contact
    loss), then changes sign on both sub-steps. Returns ``(tc, k, valid, g0, overflow)``: up to
    ``n_steps`` crossings — times refined by Newton on the harmonic solution (unused entries
    last, time +inf), which switch, whether the entry is a crossing, the switch's value at its
    sub-step's start (the side it leaves) — and whether more crossings than that were found.
    """
    gfun = lambda t, q: vm.switch_functions(t, q, omega)
    h = hb.period(omega) / n_steps
    t0 = jnp.arange(n_steps) * h

    def along(tt):  # every switch function on the harmonic solution at the instants tt
        return jax.vmap(gfun)(tt, _state(hb, coeffs, omega, tt)[0])

    # The grid nodes are at the phases 2π j / n_steps: a constant basis (no trigonometry).
    t_nodes = jnp.arange(n_steps + 1) * h
    q_nodes, v_nodes = _state_at_phases(hb, coeffs, omega, 2 * np.pi * np.arange(n_steps + 1) / n_steps)
    gv, dgv = jax.vmap(lambda t, q, v: jax.jvp(gfun, (t, q), (jnp.ones_like(t), v)))(t_nodes, q_nodes, v_nodes)
    p0, p1, m0, m1 = gv[:-1], gv[1:], dgv[:-1] * h, dgv[1:] * h
    # Extremum of the cubic at the zero of its (linearly interpolated) rate; its value there.
    turns = m0 * m1 < 0
    ts = jnp.where(turns, m0 / jnp.where(turns, m0 - m1, 1.0), 0.5)
    h00, h10, h01, h11 = 2 * ts**3 - 3 * ts**2 + 1, ts**3 - 2 * ts**2 + ts, -2 * ts**3 + 3 * ts**2, ts**3 - ts**2
    pext = h00 * p0 + h10 * m0 + h01 * p1 + h11 * m1
    grazes = turns & (jnp.sign(pext) != jnp.sign(p0)) & (jnp.sign(p0) == jnp.sign(p1))
    first_grazing = jnp.take_along_axis(ts, jnp.argmax(grazes, axis=1)[:, None], 1)[:, 0]
    grazing = jnp.any(grazes, axis=1)
    split = jnp.where(grazing, first_grazing, 0.5)
    split = jnp.clip(split, 0.05, 0.95)
    t_mid = t0 + split * h
    # The middles of the steps are the constant phases 2π (j + 1/2) / n_steps (no trigonometry:
    # it was 40 % of the search at R = 16); only the grazing steps, a few at most, are
    # evaluated at their own node, 8 at a time.
    q_half = _state_at_phases(hb, coeffs, omega, 2 * np.pi * (np.arange(n_steps) + 0.5) / n_steps)[0]
    g_mid = _set_rows(grazing, lambda r: along(t_mid[r]), jax.vmap(gfun)(t_mid, q_half))
    # Sub-steps [t0, t_mid] and [t_mid, t0 + h], in time order.
    sub_start = jnp.stack([t0, t_mid], axis=1).ravel()
    sub_h = jnp.stack([split * h, (1 - split) * h], axis=1).ravel()
    ga = jnp.stack([p0, g_mid], axis=1).reshape(2 * n_steps, -1)
    gb = jnp.stack([g_mid, p1], axis=1).reshape(2 * n_steps, -1)
    ns = ga.shape[1]
    ga, gb = ga.ravel(), gb.ravel()
    crosses = jnp.sign(ga) != jnp.sign(gb)
    n_cross = jnp.sum(crosses)
    (sel,) = jnp.nonzero(crosses, size=n_steps, fill_value=crosses.shape[0] - 1)
    valid = jnp.arange(n_steps) < n_cross
    ga, gb = ga[sel], gb[sel]
    start, width, k = sub_start[sel // ns], sub_h[sel // ns], sel % ns
    theta = jnp.where(valid, ga / jnp.where(ga != gb, ga - gb, 1.0), 0.5)

    def refine(theta, idx):  # Newton on the harmonic solution for the entries idx, dg/dt = ∂g/∂t + ∇g·q'
        st, wd, kk, ok = start[idx], width[idx], k[idx], valid[idx]

        def step(c):
            th, i, _ = c
            tc = st + th * wd
            q, v = _state(hb, coeffs, omega, tc)
            g, dgdt = jax.vmap(lambda t, q, v: jax.jvp(gfun, (t, q), (jnp.ones_like(t), v)))(tc, q, v)
            g, dg = _own(g, kk), _own(dgdt, kk) * wd
            d = jnp.where(ok & (jnp.abs(dg) > 0), g / jnp.where(jnp.abs(dg) > 0, dg, 1.0), 0.0)
            return jnp.clip(th - d, 0.0, 1.0), i + 1, jnp.max(jnp.abs(d)) > _CROSSING_STEP_TOL

        # Up to six steps (near grazing the roots are flat); fewer once every update is below
        # `_CROSSING_STEP_TOL` of the sub-step (the next would be at rounding level): mostly 3.
        init = (theta[idx], jnp.asarray(0), jnp.asarray(True))
        th = jax.lax.while_loop(lambda c: (c[1] < 6) & c[2], step, init)[0]
        return theta.at[idx].set(th, mode="drop")

    theta = _in_chunks(jnp.minimum(n_cross, n_steps), n_steps, refine, theta)
    tc = jnp.where(valid, start + theta * width, jnp.inf)
    order = _argsort_small(tc)
    return tc[order], k[order], valid[order], ga[order], n_cross > n_steps


def _piecewise_constant_monodromy(vm, hb, coeffs, omega, n_steps, crossings=None, shifted: bool = False):
    """`monodromy` for a system whose Jacobian is constant between switch crossings: exact.

    Every crossing of every switch function is found on the grid of `n_steps` steps
    (`_all_switch_crossings`); the period splits into the intervals between them, the
    Jacobian ``A`` is evaluated at each interval's midpoint and the interval is propagated by
    ``exp(A τ)``, with the saltation matrix at each crossing. A period without a crossing is
    one exponential. Costs one `expm_batch` per interval (a few per period on a rotor with
    backlash) instead of collocation on every step; exact to rounding as long as every
    crossing is found (also two in one grid step, by the search's extremum node) and there are
    at most `n_steps` of them (NaN beyond). `crossings`: the result of
    `_all_switch_crossings` where the caller has it.

    `shifted`: for the eigenvalues only, the period map from just after the first crossing
    ``t₁`` to ``t₁ + T``, ``Φ(t₁ + T, t₁) = Φ(t₁, 0) M Φ(t₁, 0)⁻¹`` (similar to ``M``). The
    Jacobian is the same on both sides of ``t = T`` (nothing switches there), so the intervals
    before the first and after the last crossing are one exponential: m for m crossings
    instead of m + 1 (2 instead of 3 on the rotor's impacting points).
    """
    period = hb.period(omega)
    n = vm.ndof
    minv = jnp.linalg.inv(vm.mass_matrix())  # once, not in every interval of the loop below

    def propagator(ta, tb):
        tm = 0.5 * (ta + tb)
        q, v = _state(hb, coeffs, omega, tm[None])
        a = _jacobian_matrix(vm, tm, q[0], v[0], omega, minv)
        return expm_batch(((tb - ta) * a)[None])[0]

    if n_switches(vm) == 0:
        return propagator(jnp.zeros(()), period)
    if crossings is None:
        crossings = _all_switch_crossings(vm, hb, coeffs, omega, n_steps)
    tc, k, valid, g0, overflow = crossings
    m = jnp.sum(valid)
    last = tc.shape[0] - 1
    a, b = _saltations(vm, hb, coeffs, omega, (tc, k, valid, g0), jnp.arange(tc.shape[0]), tc.shape[0])

    def bounds(j):
        """Interval j's ends, the crossing at its end, and whether that crossing is one."""
        if not shifted:  # [0, t₁], [t₁, t₂], ..., [t_m, T]
            ta = jnp.where(j == 0, 0.0, tc[jnp.maximum(j - 1, 0)])
            tb = jnp.where(j == m, period, tc[jnp.minimum(j, last)])
            return ta, tb, jnp.minimum(j, last), j < m
        # [t₁, t₂], ..., [t_m, t₁ + T] (across t = T); [0, T] without a crossing
        cut, wrap = m > 0, j == m - 1
        ta = jnp.where(cut, tc[jnp.minimum(j, last)], 0.0)
        tb = jnp.where(cut, jnp.where(wrap, tc[0] + period, tc[jnp.minimum(j + 1, last)]), period)
        return ta, tb, jnp.where(wrap, 0, jnp.minimum(j + 1, last)), cut

    def interval(j, p):
        ta, tb, jj, salted = bounds(j)
        p = propagator(ta, tb) @ p
        return p + jnp.where(salted, 1.0, 0.0) * jnp.outer(a[jj], b[jj] @ p)

    count = jnp.maximum(m, 1) if shifted else m + 1
    mono = jax.lax.fori_loop(0, count, interval, jnp.eye(2 * n))
    # More crossings than grid steps: the period is not resolved; say so with NaN.
    return jnp.where(overflow, jnp.nan, mono)


def monodromy(system: AbstractSystem, hb: HarmonicBalance, coeffs, omega, n_steps: int):
    """Monodromy matrix ``(2 ndof, 2 ndof)`` over the period ``2πν/Ω`` of the solution `coeffs`.

    For a system without switch functions: `n_steps` steps. With switch functions (kinks and
    jumps of the vector field, e.g. contact and side changes): the ``2 n_steps`` half-steps
    are cut at every switch crossing of the period (located by Newton on the harmonic
    solution, also two crossings in one step, as at grazing), each piece is a step of a
    smooth field, and the saltation matrix ``S = I + (f⁺ - f⁻) ∇gᵀ / (∇g · f⁻)`` is
    applied at each crossing; it is the identity at kinks, where the field is continuous. A
    period with more than ``max(8, n_steps / 2)`` crossings is not resolved: NaN. The
    variational equation is that of ``system.variational_model()`` (the sharp-switch model
    for a blended one).

    Systems whose Jacobian is constant between switches (`jacobian_piecewise_constant()`: a
    rotor with a constant-stiffness mesh and backlash, a linear system) are propagated exactly,
    one matrix exponential per interval between crossings (`_piecewise_constant_monodromy`).
    Other systems with a `structure()` (linear part plus a few reduced coordinates) are propagated
    by exponential collocation in the eigenbasis of the constant part, three Gauss stages on
    each interval, a period without crossings in its `n_steps` steps (`_structured_monodromy`,
    with the structure's stored spectrum on a frozen system); others by dense fourth-order
    Magnus steps ``exp(h/2 (A1 + A2) - √3 h²/12 [A1, A2])``.
    """
    vm = system.variational_model()
    if vm.jacobian_piecewise_constant():
        return _piecewise_constant_monodromy(vm, hb, coeffs, omega, n_steps)
    if vm.structure() is not None:
        return _structured_monodromy(vm, hb, coeffs, omega, n_steps)
    return _dense_monodromy(vm, hb, coeffs, omega, n_steps)


def default_floquet_steps(hb: HarmonicBalance) -> int:
    """Default propagator steps per period: ``max(64, 4 R)``.

    With the steps cut at the switch crossings the product converges at the Magnus order:
    on the ch3 baseline branch (R = 16, all 298 points) the largest multiplier is within
    6.9e-7 of the 1024-step value at 32 steps, 4.0e-8 at 64 and 2.4e-9 at 128
    (`benchmarks/bench_core.py` prints the check on 25 of them).
    """
    return max(64, 4 * hb.n_harmonics)


def sorted_multipliers(mono) -> Complex[Array, " m"]:
    """Eigenvalues of the monodromy matrix, largest modulus first."""
    mu = jnp.linalg.eigvals(mono)
    return mu[_argsort_small(-jnp.abs(mu))]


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
    q = _rigid_complement(system)
    return sorted_multipliers(mono if q is None else q.T @ mono @ q)


def _rigid_complement(system: AbstractSystem):
    """``Q`` of `system_multipliers` ``(2 ndof, 2 ndof - 2k)``; None without rigid modes."""
    phi = jnp.asarray(system.rigid_modes(), float)
    if phi.shape[1] == 0:
        return None
    z = jnp.zeros_like(phi)
    u = jnp.concatenate([jnp.concatenate([phi, z], axis=1), jnp.concatenate([z, phi], axis=1)], axis=0)
    return _complement(u)


#: Points per vmapped pass of `branch_multipliers`' two loops (8, 16, 32: the same time; 64 slower).
_BRANCH_CHUNK = 16


def branch_multipliers(system: AbstractSystem, hb: HarmonicBalance, coeffs_at, omega, n, n_steps: int):
    """`system_multipliers` of `monodromy` at the first `n` points of a branch; NaN past them.

    `coeffs_at(k)`: the ``(2R+1, ndof)`` coefficients of point k; `omega` ``(P,)``: the points'
    Ω. Returns ``(P, 2 ndof - 2k)``.

    On a system whose Jacobian is constant between its switches
    (`jacobian_piecewise_constant()`, e.g. a rotor with a constant-stiffness mesh and
    backlash), a period that crosses no switch is propagated by one exponential ``exp(A T)``
    of a state matrix ``A`` that depends only on the contact state, so the points that stay
    in one contact state share it (276 of the 534 points of the light Table 5.1 rotor's
    branch). Their multipliers are ``exp(λ T)``, with λ the eigenvalues of ``Qᵀ A Q``
    (``Q`` as in `system_multipliers`) computed once for the branch: equal to those of
    ``Qᵀ exp(A T) Q`` when the rigid subspace is invariant, as `system_multipliers` assumes.
    ``A`` of the first such point is the reference; another point uses it where its own
    ``A`` (at mid-period) agrees with it entry by entry to 1e-13 relative (bit for bit on
    the rotor); the others (crossings, or another contact state) are propagated over their
    period from their first crossing (`_piecewise_constant_monodromy` with `shifted`: a
    matrix similar to the monodromy, one exponential fewer). No conditional: one loop finds
    every point's crossings, a second propagates only the points that need it, with those
    crossings; both take `_BRANCH_CHUNK` points a pass, vmapped (light rotor, 534 points:
    64 → 48 ms warm, against 1.2 s more compile).
    """
    n_mu = n_multipliers(system)
    p = omega.shape[0]
    mu = jnp.full((p, n_mu), jnp.nan + 0j)
    vm = system.variational_model()

    def full(k, mu):
        return mu.at[k].set(system_multipliers(system, monodromy(system, hb, coeffs_at(k), omega[k], n_steps)))

    if not vm.jacobian_piecewise_constant() or n_switches(vm) == 0:
        return jax.lax.fori_loop(0, n, full, mu)

    minv = jnp.linalg.inv(vm.mass_matrix())
    m2 = 2 * vm.ndof

    def point(k):  # crossings, and the state matrix at mid-period
        c, w = coeffs_at(k), omega[k]
        tm = 0.5 * hb.period(w)
        q, v = _state(hb, c, w, tm[None])
        return _all_switch_crossings(vm, hb, c, w, n_steps), _jacobian_matrix(vm, tm, q[0], v[0], w, minv)

    shapes = jax.eval_shape(lambda: point(0)[0])
    store = jax.tree.map(lambda s: jnp.zeros((p, *s.shape), s.dtype), shapes)

    def scan(st, idx):  # _BRANCH_CHUNK points at a time, vmapped; the reference is the first free one
        crossings, a = jax.vmap(point)(jnp.minimum(idx, p - 1))
        free = ~jnp.any(crossings[2], axis=1) & (idx < n)
        ref = jnp.where(jnp.any(free) & ~st["has"], a[jnp.argmax(free)], st["ref"])
        same = free & jnp.all(jnp.abs(a - ref) <= 1e-13 * jnp.abs(ref), axis=(1, 2))
        keep = jnp.where(idx < n, idx, p)  # past the branch (or the buffer): dropped
        store = jax.tree.map(lambda b, x: b.at[keep].set(x, mode="drop"), st["store"], crossings)
        same = st["same"].at[keep].set(same, mode="drop")
        return dict(store=store, ref=ref, has=st["has"] | jnp.any(free), same=same)

    init = dict(store=store, ref=jnp.zeros((m2, m2)), has=jnp.zeros((), bool), same=jnp.zeros(p, bool))
    st = _in_chunks(n, p, scan, init, _BRANCH_CHUNK)
    slow = (jnp.arange(p) < n) & ~st["same"]
    (rows,) = jnp.nonzero(slow, size=p, fill_value=0)

    n_slow = jnp.sum(slow)

    def propagate(mu, idx):  # _BRANCH_CHUNK points at a time, vmapped
        ks = rows[jnp.minimum(idx, p - 1)]

        def one(k):  # only the eigenvalues are wanted: a similar matrix, one exponential fewer
            crossings = jax.tree.map(lambda b: b[k], st["store"])
            mono = _piecewise_constant_monodromy(vm, hb, coeffs_at(k), omega[k], n_steps, crossings, shifted=True)
            return system_multipliers(system, mono)

        return mu.at[jnp.where(idx < n_slow, ks, p)].set(jax.vmap(one)(ks), mode="drop")

    mu = _in_chunks(n_slow, p, propagate, mu, _BRANCH_CHUNK)
    q = _rigid_complement(system)
    lam = jnp.linalg.eigvals(st["ref"] if q is None else q.T @ st["ref"] @ q)
    fast = jnp.exp(lam[None, :] * hb.period(omega)[:, None])
    fast = jnp.take_along_axis(fast, jnp.argsort(-jnp.abs(fast), axis=1), axis=1)
    return jnp.where(st["same"][:, None], fast, mu)


def n_multipliers(system: AbstractSystem) -> int:
    """Number of multipliers `system_multipliers` returns: ``2 (ndof - k)``, k rigid modes."""
    return 2 * (system.ndof - jax.eval_shape(system.rigid_modes).shape[1])


def _complement(u):
    """An orthonormal basis ``(m, m - j)`` of the orthogonal complement of the columns of `u`
    ``(m, j)`` (full column rank, j static): one Householder reflection per column, in plain
    XLA operations (a complete QR was a LAPACK call per branch point, 38 µs on the rotor)."""
    q = jnp.eye(u.shape[0])
    for i in range(u.shape[1]):
        x = q.T @ u[:, i]  # the column in the current complement's coordinates
        sign = jnp.where(x[0] >= 0, 1.0, -1.0)
        v = x.at[0].add(sign * jnp.linalg.norm(x))
        h = jnp.eye(x.shape[0]) - 2.0 * jnp.outer(v, v) / (v @ v)  # h e₀ ∝ x: drop that column
        q = q @ h[:, 1:]
    return q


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
    `resolved` is False where the period had more switch crossings than the propagator
    resolves (`n_steps` on the exact piecewise-constant path, ``max(8, n_steps / 2)`` on the
    others): the monodromy and multipliers are then NaN and `stable` is False, but the
    stability is unknown, not decided (raise `n_steps`).
    """

    monodromy: Float[Array, "m m"]
    multipliers: Complex[Array, " m"]
    stable: Bool[Array, ""]
    resolved: Bool[Array, ""]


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
    check_frequency("floquet", omega)
    system = system.frozen()
    mono = monodromy(
        system, hb, jnp.asarray(coeffs, float), jnp.asarray(omega, float), n_steps or default_floquet_steps(hb)
    )
    mu = system_multipliers(system, mono)
    return FloquetSolution(mono, mu, jnp.abs(mu[0]) <= 1 + tol, jnp.all(jnp.isfinite(mono)))
