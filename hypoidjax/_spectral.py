"""Eigen-decomposition of a linear structure's state matrix, shared by Floquet and condensation.

For ``M q'' + C q' + K q = f`` with free rigid modes ``Φ`` (``K Φ = 0``) the state matrix
``[[0, I], [-M⁻¹K, -M⁻¹C]]`` is defective (a Jordan block at 0 per free rotation), so the rigid
modes are grounded first: ``K_g = K + ω_g² u uᵀ`` with ``u = M Φ_M`` and ``Φ_M`` the M-normalised
modes, which turns each free rotation into an oscillator of frequency ω_g. Every user gives
the grounding back exactly: Floquet through its low-rank part, the compliance by the
Woodbury identity. Then

$$A_g = \\begin{bmatrix} 0 & I \\\\ -M^{-1}K_g & -M^{-1}C \\end{bmatrix} = X\\, \\mathrm{diag}(\\lambda)\\, X^{-1},$$

computed once per solve (independent of Ω). In this basis the exponential of any time step
and the dynamic compliance at any frequency are diagonal:

$$(K_g - \\omega^2 M + i \\omega C)^{-1}
  = X_{q}\\, \\mathrm{diag}\\big(1/(i\\omega - \\lambda)\\big)\\, X^{-1}_{:, v} M^{-1},$$

with ``X_q`` the displacement rows of ``X`` and ``X⁻¹_{:,v}`` the velocity columns of ``X⁻¹``.
Eigenvector derivatives are enabled (valid for distinct eigenvalues).
"""

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Complex, Float

from . import _linalg


class StructureSpectrum(eqx.Module):
    """The grounded state matrix's eigen-decomposition and the factors its users need.

    - `lam` ``(2n,)``, `x`, `xinv` ``(2n, 2n)``: ``A_g = X diag(λ) X⁻¹``.
    - `win` ``(2n, n)``: ``X⁻¹[:, n:] M⁻¹`` (a force into the eigenbasis).
    - `ground_modes` ``(n, k)``: ``u = M Φ_M``; `ground` ω_g².
    - `mean_inverse` ``(n + k, n + k)``: inverse of ``[[K, Φ_o], [Φ_oᵀ, 0]]`` (``Φ_o`` the
      orthonormalised rigid modes): the mean response on the complement of the rigid modes.
    """

    lam: Complex[Array, " n2"]
    x: Complex[Array, "n2 n2"]
    xinv: Complex[Array, "n2 n2"]
    win: Complex[Array, "n2 n"]
    ground_modes: Float[Array, "n k"]
    ground: Float[Array, ""]
    mean_inverse: Float[Array, "nk nk"]


MAX_CONDITION = 1e7  # 1-norm condition number of the eigenvectors above which the spectrum is refused
_DEFECTIVE = (
    "the structure's state matrix is (nearly) defective: its eigenvectors' condition number is "
    "{condition:.3g}, above 1e7, so the eigenbasis compliance and Floquet would be inaccurate. A free "
    "rigid-body motion that `rigid_modes()` does not declare, or an exactly critically damped mode, "
    "does this; declare the rigid modes."
)


def structure_spectrum(m_mat, c_mat, k_mat, rigid_modes) -> StructureSpectrum:
    """[`StructureSpectrum`][hypoidjax._spectral.StructureSpectrum] of ``(M, C, K)`` with rigid modes ``Φ (n, k)``.

    ω_g² = 10⁻⁶ tr K / tr M: any positive value is exact; a small one keeps the Woodbury
    correction of the compliance free of cancellation at the lowest harmonic frequencies,
    at the price of an eigenvector condition number near 1/ω_g (about 10³ on the geared rotor).
    A condition number above `MAX_CONDITION` (a defective state matrix) is refused, never a
    silently inaccurate spectrum: a `ValueError` naming it when called with concrete arrays, NaN
    factors inside a trace (the solvers then report their failure codes).
    """
    n = m_mat.shape[0]
    minv = _linalg.inv(m_mat)
    phi = rigid_modes
    nk = phi.shape[1]
    ground = 1e-6 * jnp.trace(k_mat) / jnp.trace(m_mat)
    kg = k_mat
    u = jnp.zeros((n, 0))
    if nk:
        u = m_mat @ _gram_schmidt(phi, m_mat)
        kg = k_mat + ground * u @ u.T
    a0 = jnp.block([[jnp.zeros((n, n)), jnp.eye(n)], [-minv @ kg, -minv @ c_mat]])
    lam, x = jax.lax.linalg.eig(a0, compute_left_eigenvectors=False, enable_eigvec_derivs=True)
    xinv = _linalg.inv(x)
    condition = jnp.max(jnp.sum(jnp.abs(x), axis=0)) * jnp.max(jnp.sum(jnp.abs(xinv), axis=0))
    if not isinstance(condition, jax.core.Tracer) and not condition < MAX_CONDITION:
        raise ValueError(_DEFECTIVE.format(condition=float(condition)))
    # Inside a trace: NaN, so that the solvers report their failure codes (a host callback
    # such as `eqx.error_if` would make the compiled loops unserialisable for the program cache).
    xinv = jnp.where(condition < MAX_CONDITION, xinv, jnp.nan)
    win = xinv[:, n:] @ minv.astype(x.dtype)
    if nk:
        phio = _gram_schmidt(phi, jnp.eye(n))
        border = jnp.block([[k_mat, phio], [phio.T, jnp.zeros((nk, nk))]])
    else:
        border = k_mat
    return StructureSpectrum(lam, x, xinv, win, u, ground, _linalg.inv(border))


def _gram_schmidt(phi, w):
    """Columns of `phi` orthonormalised in the inner product ``aᵀ W b`` (k static and small).

    Plain XLA operations: the only LAPACK call of the spectrum is the eigen-decomposition, so
    that no two LAPACK kernels run side by side under a batch (see `hypoidjax._linalg`).
    """
    cols = []
    for j in range(phi.shape[1]):
        c = phi[:, j]
        for p in cols:
            c = c - (p @ w @ c) * p
        cols.append(c / jnp.sqrt(c @ w @ c))
    return jnp.stack(cols, axis=1)


def harmonic_compliance(spec: StructureSpectrum, omega_r, rhs):
    """``(K - ω² M + i ω C)⁻¹ rhs`` at the frequencies `omega_r` ``(R,)``; `rhs` ``(R, n, p)`` complex.

    The grounded compliance from the spectrum, then the grounding removed by Woodbury:
    ``H = H_g + H_g u (I/ω_g² - uᵀ H_g u)⁻¹ uᵀ H_g``. Valid for ``ω > 0``.
    """
    n = spec.win.shape[1]
    xq = spec.x[:n]
    den = 1.0 / (1j * omega_r[:, None] - spec.lam[None, :])  # (R, 2n)

    def hg(f):  # grounded compliance applied to (R, n, p)
        return jnp.einsum("ij,rj,jk,rkp->rip", xq, den, spec.win, f)

    y = hg(rhs)
    k = spec.ground_modes.shape[1]
    if k == 0:
        return y
    u = spec.ground_modes.astype(y.dtype)
    yu = hg(jnp.broadcast_to(u, (omega_r.shape[0], n, k)))
    small = jnp.eye(k) / spec.ground - jnp.einsum("ik,rip->rkp", u, yu)
    corr = _linalg.solve(small, jnp.einsum("ik,rip->rkp", u, y)) if k > 1 else jnp.einsum("ik,rip->rkp", u, y) / small
    return y + yu @ corr


def projected_compliance(spec: StructureSpectrum, left, omega_r, right, forces):
    """``Lᵀ H(ω_r) [Rt, f_r]`` at the frequencies `omega_r` ``(R,)``, without any ``n``-sized result.

    `left` ``(n, p)`` and `right` ``(n, q)`` are real and the same at every frequency (the
    condensation basis ``B``); `forces` ``(R, n)`` complex is one right-hand side per
    frequency. Returns ``(Lᵀ H_r Rt (R, p, q), Lᵀ H_r f_r (R, p))``.

    The same compliance as `harmonic_compliance`, contracted in the order that keeps every
    intermediate of size ``p``, ``q`` or ``2n``: the grounded compliance ``X_q diag(1/(iω-λ)) W``
    is sandwiched between ``[L, u]ᵀ X_q`` and ``W [Rt, u]``, which gives the four blocks of the
    Woodbury correction (``Lᵀ H_g Rt``, ``Lᵀ H_g u``, ``uᵀ H_g Rt``, ``uᵀ H_g u``) in one product.
    The condensed harmonic balance needs only ``Bᵀ H B`` and ``Bᵀ H F_e``: about 3x fewer operations
    per Newton pass on the geared rotor than projecting `harmonic_compliance`'s ``H B``.
    """
    n = spec.win.shape[1]
    p, q = left.shape[1], right.shape[1]
    u = spec.ground_modes
    k = u.shape[1]
    xl = jnp.concatenate([left, u], axis=1).T.astype(spec.x.dtype) @ spec.x[:n]  # (p + k, 2n)
    wr = spec.win @ jnp.concatenate([right, u], axis=1).astype(spec.x.dtype)  # (2n, q + k)
    wf = forces.astype(spec.x.dtype) @ spec.win.T  # (R, 2n)
    den = 1.0 / (1j * omega_r[:, None] - spec.lam[None, :])  # (R, 2n)
    y = jnp.einsum("ij,rj,jq->riq", xl, den, wr)  # (R, p + k, q + k)
    yf = jnp.einsum("ij,rj->ri", xl, den * wf)  # (R, p + k)
    if k == 0:
        return y, yf
    small = jnp.eye(k) / spec.ground - y[:, p:, q:]  # (R, k, k)
    rhs = jnp.concatenate([y[:, p:, :q], yf[:, p:, None]], axis=2)  # uᵀ H_g [Rt, f]
    corr = _linalg.solve(small, rhs) if k > 1 else rhs / small
    out = jnp.concatenate([y[:, :p, :q], yf[:, :p, None]], axis=2) + y[:, :p, q:] @ corr
    return out[:, :, :q], out[:, :, q]
