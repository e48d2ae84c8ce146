"""Condensed harmonic balance: Newton on the harmonics of the nonlinear coordinates only.

For a system that exposes its linear structure ([`hypoidjax.LinearStructure`][]),

$$M \\ddot q + C \\dot q + K q = f_e(t; \\Omega) + B\\, g(t, B^T q, B^T \\dot q; \\Omega),$$

the harmonic-balance equations of the linear part are solved exactly, harmonic by harmonic:
with the fundamental ``w = Ω/ν`` and the dynamic compliance
``H_r = (K - (r w)² M + i r w C)⁻¹``, the coefficients of every DOF are

$$Q_r = H_r (B\\, G_r + F_{e,r}),$$

where ``G`` and ``F_e`` are the harmonics of ``g`` and ``f_e``. Projecting on ``z = Bᵀ q`` leaves
``m (2R+1)`` equations in the harmonics ``Z`` of the ``m`` condensed coordinates,

$$Z - B^T H (B\\, G(Z) + F_e) = 0,$$

with ``G(Z)`` by the alternating frequency-time scheme (sample ``z, ż``, evaluate `reduced_force`,
DFT). This is the exact condensation of the linear DOFs onto the nonlinear ones used by
harmonic-balance codes for structures with local nonlinearities (e.g. NLvib's treatment of
the linear part); it gives the same solution as the full residual of
[`hypoidjax.HarmonicBalance`][] (tested to 1e-9).

**Rigid modes.** If ``K`` has null vectors ``Φ`` (a free rotation), the mean equation
``K Q_0 = B G_0 + F_{e,0}`` is solved on the complement of ``Φ`` by the bordered system
``[[K, Φ], [Φᵀ, 0]] [Q_0; λ] = [B G_0 + F_{e,0}; 0]``: the gauge is zero mean along every rigid
mode (the same gauge as the full residual), and ``λ = Φᵀ(B G_0 + F_{e,0})`` (for symmetric ``K``) is
the unbalanced rigid-mode load, which must vanish for a periodic solution to exist (the
driveline's torques balance). [`CondensedHarmonicBalance.rigid_load`][] returns it.

**Scaling.** The residual is multiplied by the scalar reduced static stiffness
``κ = m / tr(Bᵀ K⁺ B)``, so that it has the units (and the size) of the full residual's force
and one tolerance means the same in both formulations.
"""

import equinox as eqx
import jax
import jax.numpy as jnp

from .. import _linalg
from .._cache import eval_shape_memo
from .._spectral import _gram_schmidt, harmonic_compliance, projected_compliance
from .._system import AbstractSystem
from .hbm import HarmonicBalance, _aft_jacobian


def _orthonormal(phi):
    """Orthonormal basis of the span of the columns of `phi` (k static; k = 0 passes through).

    Gram-Schmidt, as the stored spectrum's bordered stiffness uses, so that both compliance
    paths give the rigid-mode loads the same signs.
    """
    if phi.shape[1] == 0:
        return phi
    return _gram_schmidt(phi, jnp.eye(phi.shape[0]))


def _mean_solve(k, phi, rhs):
    """``Q_0`` with ``K Q_0 = rhs`` on the complement of ``Φ`` and ``Φᵀ Q_0 = 0``; also ``λ``.

    `rhs` is ``(ndof, p)``; returns ``(Q_0 (ndof, p), λ (k, p))``.
    """
    n, nk = phi.shape
    if nk == 0:
        return _linalg.solve(k, rhs), jnp.zeros((0, rhs.shape[1]))
    a = jnp.block([[k, phi], [phi.T, jnp.zeros((nk, nk))]])
    sol = _linalg.solve(a, jnp.concatenate([rhs, jnp.zeros((nk, rhs.shape[1]))]))
    return sol[:n], sol[n:]


def _harmonic_solve(s, omega_r, rhs):
    """Real block form of ``(K - (rw)² M + i rw C)⁻¹`` applied to cos/sin right-hand sides.

    `omega_r` ``(R,)`` are the harmonic frequencies ``r w``; `rhs` ``(R, 2 ndof, p)`` stacks the
    cosine over the sine parts. Returns the response in the same layout. With
    ``q = a cos + b sin``: ``(K - ω²M) a + ω C b = f_c`` and ``(K - ω²M) b - ω C a = f_s``.
    """
    kd = s.K[None] - omega_r[:, None, None] ** 2 * s.M[None]
    wc = omega_r[:, None, None] * s.C[None]
    d = jnp.concatenate([jnp.concatenate([kd, wc], axis=2), jnp.concatenate([-wc, kd], axis=2)], axis=1)
    return _linalg.solve(d, rhs)


class _Compliance(eqx.Module):
    """Per-Ω condensed compliances: ``H_0 B``, ``Bᵀ H_0 B`` and their harmonic blocks."""

    hb0: jax.Array  # (ndof, m): H_0 B (on the complement of the rigid modes)
    hbr: jax.Array  # (R, 2 ndof, 2 m): real block of H_r B acting on [G_c; G_s]
    qe: jax.Array  # (ncoeff, ndof): H F_e, all DOFs
    lam_e: jax.Array  # (k,): rigid-mode load of the mean external force
    lam_b: jax.Array  # (k, m): rigid-mode load of a unit mean reduced force


class _ReducedCompliance(eqx.Module):
    """Per-Ω compliances projected on the condensed coordinates: all the residual needs."""

    z0: jax.Array  # (m, m): Bᵀ H_0 B (on the complement of the rigid modes)
    zr: jax.Array  # (R, 2m, 2m): real block of Bᵀ H_r B acting on [G_c; G_s]
    ze: jax.Array  # (ncoeff, m): Bᵀ H F_e


def _real_block(h):
    """``(R, p, q)`` complex ``H`` → the real ``(R, 2p, 2q)`` map of [cos; sin] coefficients
    (``q = Re(H F) cos - Im(H F) sin`` for ``F = f_c - i f_s``)."""
    return jnp.concatenate(
        [jnp.concatenate([h.real, h.imag], axis=2), jnp.concatenate([-h.imag, h.real], axis=2)], axis=1
    )


def _to_blocks(c):
    """``(2R+1, p, ...)`` coefficients → mean ``(p, ...)`` and ``(R, 2p, ...)`` [cos; sin] stacks."""
    rest = c.shape[1:]
    cs = c[1:].reshape(-1, 2, *rest)
    return c[0], cs.reshape(cs.shape[0], 2 * rest[0], *rest[1:])


def _from_blocks(c0, cr):
    """Inverse of `_to_blocks`."""
    p = c0.shape[0]
    rest = c0.shape[1:]
    cs = cr.reshape(cr.shape[0], 2, p, *rest).reshape(-1, p, *rest)
    return jnp.concatenate([c0[None], cs], axis=0)


def _structure_basis(system):
    """The reduction basis ``B`` of `system`'s linear structure (for its shape)."""
    return CondensedHarmonicBalance._structure(system).basis


class CondensedHarmonicBalance(eqx.Module):
    """Harmonic balance on the harmonics of ``z = Bᵀ q`` (systems with a `structure()`).

    Implements the same discretisation protocol as [`hypoidjax.HarmonicBalance`][]; the
    unknowns have shape ``(2R+1, m)`` instead of ``(2R+1, ndof)``, and `full_coeffs` recovers
    every DOF's coefficients exactly.

    **Arguments:**

    - `n_harmonics`: R, harmonics of the fundamental ``Ω/ν`` (≥ 1).
    - `n_samples`: AFT samples per period (default as for `HarmonicBalance`, > 2R).
    - `subharmonic`: ν ≥ 1 (period-ν solutions).
    """

    n_harmonics: int = eqx.field(static=True)
    n_samples: int = eqx.field(static=True, default=None)
    subharmonic: int = eqx.field(static=True, default=1)

    def __post_init__(self):
        aft = HarmonicBalance(self.n_harmonics, self.n_samples, self.subharmonic)
        self.n_samples = aft.n_samples

    @property
    def aft(self) -> HarmonicBalance:
        """The sampling/DFT machinery (a full `HarmonicBalance` with the same R, n, ν)."""
        return HarmonicBalance(self.n_harmonics, self.n_samples, self.subharmonic)

    @property
    def ncoeff(self) -> int:
        return self.aft.ncoeff

    def fundamental(self, omega):
        """Fundamental frequency ``w = Ω/ν`` of the response."""
        return self.aft.fundamental(omega)

    def period(self, omega):
        return self.aft.period(omega)

    @staticmethod
    def _structure(system: AbstractSystem):
        s = system.structure()
        if s is None:
            raise ValueError(
                f"`CondensedHarmonicBalance` needs a system with a linear structure; "
                f"{type(system).__name__}.structure() returned None (use HarmonicBalance)."
            )
        return s

    def _external_coeffs(self, system, omega):
        """Harmonics ``F_e`` ``(2R+1, ndof)`` of the external force (by the DFT of its samples)."""
        aft = self.aft
        t = jnp.asarray(aft.sample_phases()) / self.fundamental(omega)
        fe = jax.vmap(system.external_force, in_axes=(0, None))(t, omega)
        return aft.analysis() @ fe

    def compliance(self, system: AbstractSystem, omega) -> _Compliance:
        """The per-Ω compliances: one batched solve over the harmonics (the only ndof-sized work)."""
        s = self._structure(system)
        b = s.basis
        n, m = b.shape
        fe = self._external_coeffs(system, omega)
        fe0, fer = _to_blocks(fe)  # (ndof,), (R, 2 ndof)
        wr = self.fundamental(omega) * jnp.arange(1, self.n_harmonics + 1, dtype=float)
        if s.spectrum is not None:
            return self._spectral_compliance(s, wr, b, fe0, fer)
        phi = _orthonormal(s.rigid_modes)
        q0, lam0 = _mean_solve(s.K, phi, jnp.concatenate([b, fe0[:, None]], axis=1))
        bb = jnp.zeros((2 * n, 2 * m)).at[:n, :m].set(b).at[n:, m:].set(b)
        rhs = jnp.concatenate([jnp.broadcast_to(bb, (self.n_harmonics, 2 * n, 2 * m)), fer[:, :, None]], axis=2)
        qr = _harmonic_solve(s, wr, rhs)
        qe = _from_blocks(q0[:, m], qr[:, :, 2 * m])
        return _Compliance(q0[:, :m], qr[:, :, : 2 * m], qe, lam0[:, m], lam0[:, :m])

    @staticmethod
    def _spectral_compliance(s, wr, b, fe0, fer) -> _Compliance:
        """`compliance` from the structure's stored spectrum (a frozen system): no solves per Ω.

        The mean through the stored inverse of the bordered stiffness, the harmonics through
        `harmonic_compliance`; complex ``Q = H F`` with ``F = f_c - i f_s`` gives
        ``q = Re Q cos + (-Im Q) sin``.
        """
        spec = s.spectrum
        n, m = b.shape
        rhs0 = jnp.concatenate([b, fe0[:, None]], axis=1)
        q0 = spec.mean_inverse[:n, :n] @ rhs0
        lam0 = spec.mean_inverse[n:, :n] @ rhs0
        fc, fs = fer[:, :n], fer[:, n:]
        rhs = jnp.concatenate([jnp.broadcast_to(b, (wr.shape[0], n, m)), (fc - 1j * fs)[:, :, None]], axis=2)
        q = harmonic_compliance(spec, wr, rhs.astype(spec.x.dtype))  # (R, n, m + 1)
        hb_, qe = q[:, :, :m], q[:, :, m]
        hbr = _real_block(hb_)
        qer = jnp.concatenate([qe.real, -qe.imag], axis=1)
        return _Compliance(q0[:, :m], hbr, _from_blocks(q0[:, m], qer), lam0[:, m], lam0[:, :m])

    def reduced_compliance(self, system: AbstractSystem, omega) -> _ReducedCompliance:
        """`compliance` projected on ``B``: ``Bᵀ H B`` and ``Bᵀ H F_e`` only.

        From a stored spectrum by `projected_compliance` (no ``ndof``-sized intermediate);
        otherwise the projection of `compliance`.
        """
        s = self._structure(system)
        b = s.basis
        n, m = b.shape
        if s.spectrum is None:
            c = self.compliance(system, omega)
            zr = jnp.einsum("ni,rnj->rij", jnp.kron(jnp.eye(2), b), c.hbr)
            return _ReducedCompliance(b.T @ c.hb0, zr, c.qe @ b)
        fe0, fer = _to_blocks(self._external_coeffs(system, omega))
        wr = self.fundamental(omega) * jnp.arange(1, self.n_harmonics + 1, dtype=float)
        spec = s.spectrum
        bm = b.T @ spec.mean_inverse[:n, :n]
        hbb, hbf = projected_compliance(spec, b, wr, b, fer[:, :n] - 1j * fer[:, n:])
        ze = _from_blocks(bm @ fe0, jnp.concatenate([hbf.real, -hbf.imag], axis=1))
        return _ReducedCompliance(bm @ b, _real_block(hbb), ze)

    @staticmethod
    def _scale(comp: _ReducedCompliance):
        """``κ = m / tr(Bᵀ H_0 B)``: the reduced static stiffness (residual in force units)."""
        return comp.z0.shape[0] / jnp.trace(comp.z0)

    def _apply(self, system, comp: _Compliance, g):
        """All DOFs' coefficients ``H (B G + F_e)`` from the reduced-force harmonics ``G (2R+1, m)``."""
        g0, gr = _to_blocks(g)
        q0 = comp.hb0 @ g0
        qr = jnp.einsum("rij,rj->ri", comp.hbr, gr)
        return _from_blocks(q0, qr) + comp.qe

    @staticmethod
    def _apply_reduced(comp: _ReducedCompliance, g):
        """``Bᵀ H (B G + F_e)`` ``(2R+1, m)`` from the reduced-force harmonics ``G``."""
        g0, gr = _to_blocks(g)
        return _from_blocks(comp.z0 @ g0, jnp.einsum("rij,rj->ri", comp.zr, gr)) + comp.ze

    def _reduced_samples(self, system, x, omega):
        """Samples ``(t, z, ż)`` of the condensed coordinates."""
        t, z, zd, _ = self.aft.states(x, omega)
        return t, z, zd

    def _reduced_harmonics(self, system, x, omega):
        t, z, zd = self._reduced_samples(system, x, omega)
        g = jax.vmap(system.reduced_force, in_axes=(0, 0, 0, None))(t, z, zd, omega)
        return self.aft.analysis() @ g

    def _residual_and_compliance(self, system, x, omega):
        comp = self.reduced_compliance(system, omega)
        z = self._apply_reduced(comp, self._reduced_harmonics(system, x, omega))
        return self._scale(comp) * (x - z), comp

    def residual(self, system: AbstractSystem, x, omega):
        """``κ (Z - Bᵀ H (B G(Z) + F_e))``, shape ``(2R+1, m)``."""
        return self._residual_and_compliance(system, x, omega)[0]

    def linearise(self, system: AbstractSystem, x, omega):
        """Flattened residual and its Jacobian ``(R, ∂R/∂Z, ∂R/∂Ω)`` in one pass.

        ``∂R/∂Z = κ (I - Bᵀ H B P (∂g/∂z E + ∂g/∂ż E'))`` with the per-sample reduced-force
        Jacobians from autodiff (``2m`` forward passes); ``∂R/∂Ω`` (through the compliances,
        the sampling instants and the force) is one JVP. (Assembling ``∂R/∂Ω`` by the chain rule
        from a forward pass in ``(t, z, ż, Ω)`` instead measured 1.2x slower on the rotor.)
        """
        (r, comp), (jw, _) = jax.jvp(
            lambda om: self._residual_and_compliance(system, x, om), (omega,), (jnp.ones_like(omega),)
        )
        t, z, zd = self._reduced_samples(system, x, omega)
        gz, gzd = jax.vmap(jax.jacfwd(system.reduced_force, argnums=(1, 2)), in_axes=(0, 0, 0, None))(t, z, zd, omega)
        jg = _aft_jacobian(self.n_harmonics, self.aft.n_samples, gz, self.fundamental(omega) * gzd)  # dG/dZ
        g0, gr = _to_blocks(jg)  # (m, ncoeff, m), (R, 2m, ncoeff, m)
        z0 = comp.z0 @ g0.reshape(g0.shape[0], -1)
        zr = jnp.einsum("rij,rjk->rik", comp.zr, gr.reshape(gr.shape[0], gr.shape[1], -1))
        jz = _from_blocks(z0, zr).reshape(x.size, x.size)
        jx = self._scale(comp) * (jnp.eye(x.size) - jz)
        return r.ravel(), jx, jw.ravel()

    def jacobian(self, system: AbstractSystem, x, omega):
        """``(∂R/∂Z, ∂R/∂Ω)``."""
        _, jx, jw = self.linearise(system, x, omega)
        return jx, jw

    def initial_coeffs(self, system: AbstractSystem):
        """Harmonics of ``Bᵀ q_ref`` (the constant reference state)."""
        b = self._structure(system).basis
        return jnp.zeros((self.ncoeff, b.shape[1])).at[0].set(b.T @ system.reference_state())

    def unknown_shape(self, system: AbstractSystem) -> tuple[int, int]:
        """``(2R+1, m)``: the condensed coordinates' harmonics."""
        # Shapes only: an abstract evaluation traces the structure but computes nothing (built
        # eagerly, the rotor's structure is 1.4 s of small compiles in a new process), once
        # per system layout.
        return (self.ncoeff, eval_shape_memo(_structure_basis, system).shape[1])

    def full_coeffs(self, system: AbstractSystem, x, omega):
        """Every DOF's coefficients ``(2R+1, ndof)``: ``Q = H (B G(Z) + F_e)``."""
        comp = self.compliance(system, omega)
        return self._apply(system, comp, self._reduced_harmonics(system, x, omega))

    def reduce_coeffs(self, system: AbstractSystem, coeffs, omega):
        """The unknowns ``Z = Bᵀ Q`` (projection of every DOF's coefficients)."""
        del omega
        return jnp.asarray(coeffs) @ self._structure(system).basis

    def rigid_load(self, system: AbstractSystem, x, omega):
        """Unbalanced mean load along each rigid mode, ``Φᵀ (B G_0 + F_{e,0})`` ``(k,)``.

        Zero (to rounding) when the system's mean torques balance; a periodic solution needs it.
        Φ is orthonormalised, so the value is in force units along unit modal directions.
        """
        comp = self.compliance(system, omega)
        g0 = self._reduced_harmonics(system, x, omega)[0]
        return comp.lam_e + comp.lam_b @ g0
