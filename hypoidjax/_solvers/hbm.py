"""Multi-term harmonic balance with the alternating frequency-time (AFT) scheme (eqs 3.32-3.48).

Unknowns are the harmonic coefficients ``X`` (shape ``(2R+1, ndof)``, layout of
[`hypoidjax._fourier`][]) of a period-ν solution with fundamental frequency ``w = Ω/ν``:

$$q(t) = X_0 + \\sum_{r=1}^{R} X_{2r-1} \\cos(r w t) + X_{2r} \\sin(r w t).$$

The residual samples ``q, q', q''`` at ``n`` equally spaced instants of the period
``T = 2πν/Ω``, evaluates ``M q'' - F(t, q, q'; Ω)`` at every sample (the text's enhancement:
all forces, not only the backlash function, go through the DFT, eq 3.46) and projects back
onto the harmonics by the DFT. The Jacobian comes from autodiff; Newton is optimistix's.
"""

import functools

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int

from .._fourier import basis, derivative_matrix, n_coeffs
from .._results import RESULTS
from .._system import AbstractSystem
from .._validation import check_dof, check_frequency, check_int


class HarmonicBalance(eqx.Module):
    """Static discretisation of a periodic solution: harmonics, samples, sub-harmonic order.

    **Arguments:**

    - `n_harmonics`: R, the number of harmonics of the fundamental ``Ω/ν`` (≥ 1).
    - `n_samples`: n, AFT samples per period ``2πν/Ω``; must exceed ``2R`` (eq 3.45). The
      default ``n = 16 R`` (rounded up to a power of two) comes from the convergence study
      in ``benchmarks/bench_samples.py``: the backlash kink makes the DFT converge only
      algebraically in n.
    - `subharmonic`: ν ≥ 1; period-ν solutions (chapter 4). Mesh harmonic a sits at
      response harmonic ``a ν``.
    """

    n_harmonics: int = eqx.field(static=True)
    n_samples: int = eqx.field(static=True, default=None)
    subharmonic: int = eqx.field(static=True, default=1)

    def __post_init__(self):
        r = check_int("HarmonicBalance", "n_harmonics", self.n_harmonics, 1)
        if self.n_samples is None:
            self.n_samples = default_samples(r)

    def __check_init__(self):
        r = self.n_harmonics
        check_int("HarmonicBalance", "subharmonic", self.subharmonic, 1)
        check_int(
            "HarmonicBalance",
            "n_samples",
            self.n_samples,
            2 * r + 1,
            f"an integer > 2 R = {2 * r} (R = {r} harmonics need at least {2 * r + 1} samples)",
        )

    @property
    def ncoeff(self) -> int:
        return n_coeffs(self.n_harmonics)

    def fundamental(self, omega):
        """Fundamental frequency ``w = Ω/ν`` of the response."""
        return omega / self.subharmonic

    def period(self, omega):
        return 2 * jnp.pi * self.subharmonic / omega

    def sample_phases(self) -> np.ndarray:
        return 2 * np.pi * np.arange(self.n_samples) / self.n_samples

    def synthesis(self) -> Float[Array, "n ncoeff"]:
        """``E``: coefficients → samples."""
        return jnp.asarray(basis(self.sample_phases(), self.n_harmonics))

    def analysis(self) -> Float[Array, "ncoeff n"]:
        """``P``: samples → coefficients (the DFT; exact inverse of ``E`` on R harmonics)."""
        e = basis(self.sample_phases(), self.n_harmonics)
        w = np.full(self.ncoeff, 2.0 / self.n_samples)
        w[0] = 1.0 / self.n_samples
        return jnp.asarray(e.T * w[:, None])

    def states(self, coeffs, omega):
        """Samples ``(t, q, q', q'')`` of the period from the coefficients."""
        e = self.synthesis()
        d = jnp.asarray(derivative_matrix(self.n_harmonics))
        w = self.fundamental(omega)
        t = jnp.asarray(self.sample_phases()) / w
        q = e @ coeffs
        v = w * (e @ (d @ coeffs))
        a = w**2 * (e @ (d @ (d @ coeffs)))
        return t, q, v, a

    def _raw_residual(self, system: AbstractSystem, coeffs, omega):
        t, q, v, a = self.states(coeffs, omega)
        f = jax.vmap(system.force, in_axes=(0, 0, 0, None))(t, q, v, omega)
        return self.analysis() @ (a @ system.mass_matrix().T - f)

    def residual(self, system: AbstractSystem, coeffs, omega):
        """Harmonic-balance residual ``P (M q'' - F)`` of shape ``(2R+1, ndof)`` (eq 3.46).

        With rigid modes Φ (`system.rigid_modes()`, k > 0) the mean row's projection on Φ,
        which does not depend on the coefficients, is replaced by the gauge ``s Φᵀ X_0``
        (zero mean along each rigid mode, ``s`` = `gauge_scale`), so that the Jacobian is
        regular; the removed part is [`HarmonicBalance.rigid_load`][]. Unchanged for k = 0.
        """
        r = self._raw_residual(system, coeffs, omega)
        phi = rigid_basis(system)
        if phi.shape[1] == 0:
            return r
        r0 = r[0] - phi @ (phi.T @ r[0]) + self.gauge_scale(system, omega) * (phi @ (phi.T @ coeffs[0]))
        return r.at[0].set(r0)

    def gauge_scale(self, system: AbstractSystem, omega):
        """Stiffness-like weight of the rigid-mode gauge rows: ``mean(diag M) w²``."""
        return jnp.mean(jnp.diag(system.mass_matrix())) * self.fundamental(omega) ** 2

    def rigid_load(self, system: AbstractSystem, coeffs, omega):
        """Mean generalised force along each (orthonormalised) rigid mode, ``Φᵀ F̄`` ``(k,)``.

        The gauge removes these k equations from the residual; a periodic solution needs
        them to vanish (the mean torques balance), and `solve_hbm` checks it.
        """
        phi = rigid_basis(system)
        return -(phi.T @ self._raw_residual(system, coeffs, omega)[0])

    def jacobian(self, system: AbstractSystem, coeffs, omega):
        """Jacobian of the flattened residual: ``(∂R/∂X, ∂R/∂Ω)``, shapes ``(N, N)`` and ``(N,)``."""
        _, jx, jw = self.linearise(system, coeffs, omega)
        return jx, jw

    def linearise(self, system: AbstractSystem, coeffs, omega):
        """Flattened residual and its Jacobian ``(R, ∂R/∂X, ∂R/∂Ω)`` in one pass.

        Structured AFT form: with ``P E = I`` on the R harmonics (``n > 2R``),
        ``∂R/∂X = w² D² ⊗ M - P (∂F/∂q E + w ∂F/∂q' E D)``, with the per-sample force
        Jacobians from autodiff (``2 ndof`` forward passes instead of ``N``) and both force
        terms built from the per-sample Jacobians' DFTs (`_aft_jacobian`); equal to
        ``jax.jacfwd`` of the residual to rounding (tested). ``∂R/∂Ω`` is one JVP.
        """
        d = derivative_matrix(self.n_harmonics)
        w = self.fundamental(omega)
        t, q, v, _ = self.states(coeffs, omega)
        fq, fv = jax.vmap(jax.jacfwd(system.force, argnums=(1, 2)), in_axes=(0, 0, 0, None))(t, q, v, omega)
        jx = w**2 * jnp.einsum("rs,ij->risj", jnp.asarray(d @ d), system.mass_matrix()) - _aft_jacobian(
            self.n_harmonics, self.n_samples, fq, w * fv
        )
        phi = rigid_basis(system)
        if phi.shape[1] > 0:
            pp = phi @ phi.T
            j0 = jnp.einsum("ik,ksj->isj", jnp.eye(pp.shape[0]) - pp, jx[0])
            j0 = j0.at[:, 0, :].add(self.gauge_scale(system, omega) * pp)
            jx = jx.at[0].set(j0)
        n = coeffs.size
        r, jw = jax.jvp(lambda om: self.residual(system, coeffs, om), (omega,), (jnp.ones_like(omega),))
        return r.ravel(), jx.reshape(n, n), jw.ravel()

    def initial_coeffs(self, system: AbstractSystem):
        """Coefficients of the constant reference state (start guess)."""
        return jnp.zeros((self.ncoeff, system.ndof)).at[0].set(system.reference_state())

    def unknown_shape(self, system: AbstractSystem) -> tuple[int, int]:
        """Shape of the Newton unknowns: all DOFs' coefficients ``(2R+1, ndof)``."""
        return (self.ncoeff, system.ndof)

    def full_coeffs(self, system: AbstractSystem, x, omega):
        """All DOFs' coefficients ``(2R+1, ndof)`` from the unknowns (the identity here)."""
        del system, omega
        return x

    def reduce_coeffs(self, system: AbstractSystem, coeffs, omega):
        """The unknowns from all DOFs' coefficients (the identity here)."""
        del system, omega
        return coeffs


@functools.cache
def _product_tables(n_harmonics: int, n_samples: int) -> tuple[np.ndarray, np.ndarray]:
    """Where each entry of ``P diag(g) E`` and of ``P diag(g) E D`` takes its two terms from
    the DFT coefficients ``[C_0..C_2R, S_0..S_2R, 0]`` of g (``C_m, S_m = Σ_t g_t (cos, sin)(m θ_t)
    / n``), from the products of the trigonometric basis:

    - mean row: ``C_s`` (cosine column s), ``S_s`` (sine column);
    - cosine row r: ``2 C_r`` (mean column), ``C_{r-s} + C_{r+s}``, ``S_{s+r} + S_{s-r}``;
    - sine row r: ``2 S_r``, ``S_{r+s} + S_{r-s}``, ``C_{r-s} - C_{r+s}``;

    with ``C_{-m} = C_m``, ``S_{-m} = -S_m``; ``D`` moves column ``2s-1`` to ``2s`` times s and
    ``2s`` to ``2s-1`` times -s. Returns ``(index, coef)``, both ``(2, ncoeff, ncoeff, 2)``
    (the `E` and the `E D` tables; the last axis the two terms). Exact for any ``n > 2R``:
    harmonics past ``n/2`` alias back (``C_k = C_{n-k}``, ``S_k = -S_{n-k}``).
    """
    m = 2 * n_harmonics + 1
    zero = 2 * m  # the appended zero

    def folded(k):  # |k| aliased into 0..n/2, and the sign S_k takes there (C_k keeps its own)
        sign, k = float(np.sign(k)), abs(k) % n_samples
        return (n_samples - k, -sign) if k > n_samples // 2 else (k, sign)

    def c(k):  # C_k
        return (folded(k)[0], 1.0)

    def sn(k):  # S_k
        k, sign = folded(k)
        return (m + k, sign)

    def entry(row, col):
        (ra, ka), (ca, kb) = (row, col)
        if ra == 0:  # the mean row
            return [c(0), (zero, 0.0)] if ca == 0 else [c(kb) if ca == 1 else sn(kb), (zero, 0.0)]
        if ca == 0:
            return [(c(ka)[0], 2.0) if ra == 1 else (sn(ka)[0], 2.0 * sn(ka)[1]), (zero, 0.0)]
        if ra == 1 and ca == 1:
            return [c(ka - kb), c(ka + kb)]
        if ra == 1:
            return [sn(kb + ka), sn(kb - ka)]
        if ca == 1:
            return [sn(ka + kb), sn(ka - kb)]
        cm, cp = c(ka - kb), c(ka + kb)
        return [cm, (cp[0], -cp[1])]

    def kind(i):  # (0 mean | 1 cosine | 2 sine, harmonic)
        return (0, 0) if i == 0 else (1 if i % 2 else 2, (i + 1) // 2)

    index = np.full((2, m, m, 2), zero)
    coef = np.zeros((2, m, m, 2))
    for i in range(m):
        for j in range(m):
            for t, (k, v) in enumerate(entry(kind(i), kind(j))):
                index[0, i, j, t], coef[0, i, j, t] = k, v
            if j > 0:  # (A D)[:, 2s] = s A[:, 2s-1], (A D)[:, 2s-1] = -s A[:, 2s]
                s_h = (j + 1) // 2
                src, scale = (j - 1, s_h) if j % 2 == 0 else (j + 1, -s_h)
                for t, (k, v) in enumerate(entry(kind(i), kind(src))):
                    index[1, i, j, t], coef[1, i, j, t] = k, scale * v
    return index, coef


def _aft_jacobian(n_harmonics: int, n_samples: int, a, b):
    """``Σ_t P[r, t] (A[t, i, j] E[t, s] + B[t, i, j] (E D)[t, s])`` as ``(r, i, s, j)``.

    The AFT Jacobian's two force terms (A the per-sample Jacobian in q, B that in q' times
    the fundamental frequency), from the DFT of A and B along the samples: each entry of
    ``P diag(g) E`` is a sum of two of g's DFT coefficients up to harmonic 2R
    (`_product_tables`), so the ``(ncoeff, n) @ (n, ncoeff)`` products become one real FFT (of
    A and B stacked) and a gather, equal to rounding (tested): ``O(k² (n log n + R²))`` instead of ``O(k² n R²)``.
    Whole continuation loops against the products (one process, alternating runs): the ch3
    pair at R = 16 without Floquet 40-42 → 35-36 ms, at R = 32 185 → 181 ms (unchanged); the
    light Table 5.1 rotor (condensed, k = 2, R = 8) 85 → 78 ms, with Floquet 139 → 129 ms. One
    FFT of both instead of one each: the ch3 loop 36.3 → 33.2 ms (rotor within the noise).
    """
    index, coef = _product_tables(n_harmonics, n_samples)
    m, n = 2 * n_harmonics + 1, n_samples

    def coefficients(g):  # [C_0..C_{n/2}, S_0..S_{n/2}] padded to the table's layout
        f = jnp.fft.rfft(g, axis=0) / n
        top = min(m, f.shape[0])
        pad = [(0, m - top)] + [(0, 0)] * (g.ndim - 1)
        cs = jnp.concatenate([jnp.pad(f.real[:top], pad), jnp.pad(-f.imag[:top], pad)], axis=0)
        return jnp.concatenate([cs, jnp.zeros((1, *g.shape[1:]))], axis=0)

    ca, cb = coefficients(jnp.stack([a, b], axis=1)).swapaxes(0, 1)  # one FFT for both
    w = coef[..., None, None]
    out = jnp.sum(w[0] * ca[index[0]] + w[1] * cb[index[1]], axis=2)  # (r, s, i, j)
    return jnp.transpose(out, (0, 2, 1, 3))


def rigid_basis(system: AbstractSystem) -> Float[Array, "ndof k"]:
    """Orthonormal basis of the span of `system.rigid_modes()` (``(ndof, 0)`` when none)."""
    phi = jnp.asarray(system.rigid_modes(), float)
    if phi.ndim != 2 or phi.shape[0] != system.ndof:
        raise ValueError(f"`{type(system).__name__}.rigid_modes()` has shape {phi.shape}; expected ({system.ndof}, k).")
    if phi.shape[1] == 0:
        return phi
    return jnp.linalg.qr(phi)[0]


def default_samples(n_harmonics: int) -> int:
    """Default AFT samples for R harmonics: 16 R rounded up to a power of two (≥ 64)."""
    return int(max(64, 2 ** int(np.ceil(np.log2(16 * n_harmonics)))))


def signal_statistics(hb: HarmonicBalance, coeffs, dof: int = 0, n_fine: int | None = None):
    """``(mean, rms, max, min)`` of DOF `dof`; RMS of the signal minus its mean (what the text plots)."""
    c = coeffs[:, check_dof("signal_statistics", dof, coeffs.shape[1])]
    mean = c[0]
    rms = jnp.sqrt(0.5 * jnp.sum(c[1:] ** 2))
    n_fine = n_fine or 4 * hb.n_samples
    phase = np.linspace(0.0, 2 * np.pi, n_fine, endpoint=False)
    x = jnp.asarray(basis(phase, hb.n_harmonics)) @ c
    return mean, rms, jnp.max(x), jnp.min(x)


class HBMSolution(eqx.Module):
    """A harmonic-balance solution at one frequency.

    - `coeffs`: ``(2R+1, ndof)`` harmonic coefficients of every DOF. `omega`: Ω.
    - `residual_norm`: max-norm of the residual at the solution. `iterations`: Newton steps.
    - `result`: [`hypoidjax.RESULTS`][]; `converged` is ``result == successful``.
    - `unknowns`: the discretisation's Newton unknowns (`hb.unknown_shape(system)`; equal to
      `coeffs` for [`hypoidjax.HarmonicBalance`][], the condensed coordinates' harmonics for
      [`hypoidjax.CondensedHarmonicBalance`][]).
    """

    coeffs: Float[Array, "ncoeff ndof"]
    omega: Float[Array, ""]
    residual_norm: Float[Array, ""]
    iterations: Int[Array, ""]
    result: RESULTS
    unknowns: Float[Array, "ncoeff m"]

    @property
    def converged(self):
        return self.result == RESULTS.successful


def _start_unknowns(system: AbstractSystem, hb, coeffs0, omega):
    """Start unknowns from `coeffs0`: the unknowns themselves or every DOF's coefficients."""
    if coeffs0 is None:
        return hb.initial_coeffs(system)
    c = jnp.asarray(coeffs0, float)
    shape = tuple(hb.unknown_shape(system))
    if c.shape == shape:
        return c
    if c.shape == (hb.ncoeff, system.ndof):
        return hb.reduce_coeffs(system, c, omega)
    raise ValueError(
        f"`solve_hbm(coeffs0=...)` has shape {c.shape}; expected the unknowns {shape} or every DOF's "
        f"coefficients {(hb.ncoeff, system.ndof)}."
    )


def check_excitation_periodic(where: str, system) -> None:
    """Refuse a system whose force is not periodic with the excitation (harmonic balance needs it)."""
    if not system.excitation_periodic():
        raise ValueError(
            f"`{where}`: {type(system).__name__} has parts periodic at frequencies incommensurate with the "
            "excitation (time-varying bearings); harmonic balance needs a periodic force: use "
            "`system.time_invariant()` (roller-pass averaged) for HBM and integrate the time-varying "
            "system in time."
        )


def solve_hbm(
    system: AbstractSystem,
    omega,
    hb,
    coeffs0=None,
    *,
    rtol: float = 1e-10,
    atol: float = 1e-10,
    max_steps: int = 50,
    damped_fallback: bool = True,
    throw: bool = False,
) -> HBMSolution:
    """Solve the harmonic-balance equations at fixed Ω by Newton (optimistix).

    **Arguments:** `hb` any discretisation ([`hypoidjax.HarmonicBalance`][] or
    [`hypoidjax.CondensedHarmonicBalance`][]); `coeffs0` the start, either the unknowns or
    every DOF's coefficients ``(2R+1, ndof)`` (default `hb.initial_coeffs`).

    If plain Newton fails (near grazing contact the residual is only piecewise smooth) and
    `damped_fallback` is set, a Levenberg-Marquardt solve from the same start is tried,
    which damps the steps.
    A point is reported converged only if the final residual max-norm is below
    ``100 atol`` and finite, and, for a system with rigid modes, the mean load along them
    (`hb.rigid_load`, the equations the gauge replaces) is below ``100 atol`` too.
    """
    check_frequency("solve_hbm", omega)
    kwargs = dict(rtol=rtol, atol=atol, max_steps=max_steps, damped_fallback=damped_fallback, throw=throw)
    return _solve_hbm(system, omega, hb, coeffs0, **kwargs)


@eqx.filter_jit
def _solve_hbm(system, omega, hb, coeffs0, *, rtol, atol, max_steps, damped_fallback, throw) -> HBMSolution:
    """`solve_hbm` once its frequency is checked (compiled)."""
    import optimistix as optx  # here: `import hypoidjax` does not pay for it

    check_excitation_periodic("solve_hbm", system)
    system = system.frozen()
    omega = jnp.asarray(omega, float)
    x0 = _start_unknowns(system, hb, coeffs0, omega)
    fn = lambda x, w: hb.residual(system, x, w)
    newton = optx.root_find(fn, optx.Newton(rtol=rtol, atol=atol), x0, omega, max_steps=max_steps, throw=False)

    def fallback(_):
        s = optx.root_find(
            fn,
            optx.LevenbergMarquardt(rtol=rtol, atol=atol),
            x0,
            omega,
            max_steps=4 * max_steps,
            throw=False,
        )
        return s.value, s.stats["num_steps"]

    ok = newton.result == optx.RESULTS.successful
    if damped_fallback:
        value, steps = jax.lax.cond(ok, lambda _: (newton.value, newton.stats["num_steps"]), fallback, None)
    else:
        value, steps = newton.value, newton.stats["num_steps"]
    rnorm = jnp.max(jnp.abs(fn(value, omega)))
    good = jnp.isfinite(rnorm) & (rnorm < 100 * atol)
    if rigid_basis(system).shape[1] > 0 and hasattr(hb, "rigid_load"):
        good = good & (jnp.max(jnp.abs(hb.rigid_load(system, value, omega))) < 100 * atol)
    result = RESULTS.where(good, RESULTS.successful, RESULTS.nonlinear_divergence)
    sol = HBMSolution(hb.full_coeffs(system, value, omega), omega, rnorm, steps, result, value)
    if throw:
        sol = result.error_if(sol, result != RESULTS.successful)
    return sol
