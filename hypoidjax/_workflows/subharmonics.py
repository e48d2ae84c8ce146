"""Sub-harmonic (period-ν) branches: branch switching at period doublings and starts from NI states.

Chapter 4 follows period-2 and period-3 solutions of the gear pair with the multi-term HBM
(Figs 4.1, 4.4, 4.5). Two ways in:

- **Branch switching** ([`hypoidjax.switch_at_period_doubling`][]). At a period-doubling
  point of a period-1 branch a Floquet multiplier leaves the unit circle through -1. Its
  monodromy eigenvector ``v`` (``jnp.linalg.eig``) starts the critical variational solution
  ``p(t)``, integrated over one period along the HBM orbit (a `jax.jvp` of the vector field,
  diffrax); ``p(t + T) = -p(t)`` extends it to ``2T``. The seed ``x₁(t) + ε p(t)`` is fitted
  with harmonics of ``Ω/2`` and solved as a ν = 2 HBM problem just on the unstable side of
  the doubling; then the period-2 branch is continued both ways.
- **From a numerical-integration state** ([`hypoidjax.branch_from_state`][]): the last ν
  excitation periods of a recorded steady state are fitted with harmonics of ``Ω/ν``
  (`hypoidjax.fit_samples`), solved as a period-ν HBM problem and continued both ways.
  This is how period-3 branches (born in folds, not in doublings) are found.

A period-ν HBM problem also has every period-1 solution among its roots. Each point's
`subharmonic_content` (RMS of the harmonics that are not multiples of ν over the total RMS)
says whether it is a genuine period-ν motion; each half-branch is cut where it falls back
onto the period-1 branch (the content drops below `min_content`).
"""

import diffrax as dfx
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._fourier import fit_samples, n_coeffs, state_at
from .._solvers.continuation import BIFURCATION_LABELS, Branch, continuation
from .._solvers.floquet import monodromy
from .._solvers.hbm import HarmonicBalance, solve_hbm
from .._solvers.integrate import SteadyState, tangent_field
from .._system import AbstractSystem
from .._validation import check_int, check_positive


__all__ = [
    "SubharmonicBranch",
    "branch_from_state",
    "embed_coeffs",
    "period_doubling_points",
    "subharmonic_content",
    "switch_at_period_doubling",
    "unstable_ranges",
]


def embed_coeffs(coeffs, nu_from: int, nu_to: int, n_harmonics: int):
    """Re-express period-`nu_from` coefficients as period-`nu_to` ones (`nu_to` a multiple).

    Harmonic ``r`` of ``Ω/ν₁`` is harmonic ``r ν₂/ν₁`` of ``Ω/ν₂``; harmonics beyond
    `n_harmonics` are dropped. Layout ``[mean, cos1, sin1, ...]``, shape ``(2R+1, ndof)``.
    """
    if nu_to % nu_from:
        raise ValueError(f"`embed_coeffs(nu_to={nu_to})`: expected a multiple of nu_from={nu_from}.")
    coeffs = np.asarray(coeffs, float)
    m = nu_to // nu_from
    out = np.zeros((n_coeffs(n_harmonics), coeffs.shape[1]))
    out[0] = coeffs[0]
    for r in range(1, (coeffs.shape[0] - 1) // 2 + 1):
        k = r * m
        if k > n_harmonics:
            break
        out[2 * k - 1], out[2 * k] = coeffs[2 * r - 1], coeffs[2 * r]
    return out


def subharmonic_content(coeffs, nu: int, dof: int = 0):
    """RMS of the harmonics of ``Ω/ν`` that are not multiples of ν, over the RMS of all of them.

    0 for a period-1 motion written in period-ν form, of order 1 for a genuine sub-harmonic.
    Works on ``(2R+1, ndof)`` or batched ``(..., 2R+1, ndof)`` coefficients.
    """
    c = np.asarray(coeffs)[..., 1:, dof]
    r = np.repeat(np.arange(1, c.shape[-1] // 2 + 1), 2)
    total = np.sum(c**2, axis=-1)
    sub = np.sum(np.where(r % nu != 0, c**2, 0.0), axis=-1)
    return np.sqrt(sub / np.maximum(total, 1e-300))


def period_doubling_points(branch: Branch) -> list[tuple[int, float]]:
    """``(index, Ω)`` of the period-doubling labels of a branch, in branch order."""
    return [(i, w) for i, lab, w in branch.bifurcations() if lab == "period-doubling"]


def unstable_ranges(omega, stable, multipliers, valid=None, saddles: bool = False) -> list[tuple[float, float]]:
    """Ω intervals covered by unstable points of a branch, merged (the union over the branch).

    A run of consecutive unstable points spans ``[min Ω, max Ω]`` of the run extended half-way to
    the neighbouring stable points. With ``saddles=False`` (default) points whose leading
    multiplier is real and > 1 (the middle branch between two folds: a jump, not a new motion)
    do not count; what remains are the period-doubling and Neimark-Sacker instabilities that
    signal sub-harmonic, quasi-periodic or chaotic motion (section 4.3.4).
    """
    omega = np.asarray(omega, float)
    mu = np.asarray(multipliers)[:, 0]
    bad = ~np.asarray(stable, bool)
    if valid is not None:
        bad &= np.asarray(valid, bool)
    if not saddles:
        saddle = (np.abs(mu.imag) <= 1e-6 * np.abs(mu)) & (mu.real > 0)
        bad &= ~saddle
    spans = []
    i, n = 0, len(omega)
    while i < n:
        if not bad[i]:
            i += 1
            continue
        j = i
        while j + 1 < n and bad[j + 1]:
            j += 1
        lo_i, hi_i = max(i - 1, 0), min(j + 1, n - 1)
        w = omega[i : j + 1]
        ends = [0.5 * (omega[lo_i] + omega[i]), 0.5 * (omega[hi_i] + omega[j])]
        spans.append((float(min(w.min(), *ends)), float(max(w.max(), *ends))))
        i = j + 1
    spans.sort()
    merged: list[list[float]] = []
    for a, b in spans:
        if merged and a <= merged[-1][1]:
            merged[-1][1] = max(merged[-1][1], b)
        else:
            merged.append([a, b])
    return [(a, b) for a, b in merged]


class SubharmonicBranch(eqx.Module):
    """A period-ν branch continued both ways from a seed solution.

    - `down`, `up`: the [`hypoidjax.Branch`][]es continued from the seed towards lower and
      higher Ω (each starts at the seed).
    - `subharmonic`: ν. `seed_omega`, `seed_coeffs`: the seed solution.
    - `min_content`: points with `subharmonic_content` below it count as period-1.

    `to_numpy()` joins the halves in branch order (low-Ω end first), cut where each half
    falls back onto the period-1 branch.
    """

    down: Branch
    up: Branch
    subharmonic: int = eqx.field(static=True)
    seed_omega: float = eqx.field(static=True)
    seed_coeffs: jax.Array
    min_content: float = eqx.field(static=True, default=0.02)

    @staticmethod
    def _half(branch: Branch, nu: int, min_content: float, seed, seed_omega: float) -> tuple[dict, bool]:
        """Genuine points of one half, and whether it closed a loop back onto the seed."""
        d = branch.to_numpy()
        if nu == 1:
            content = np.ones(len(d["omega"]))
        else:
            content = subharmonic_content(d["coeffs"], nu, branch.dof)
        low = np.nonzero(content < min_content)[0]
        n = int(low[0]) if len(low) else len(content)
        # Passing through the doubling point where it meets the period-1 branch, the content
        # has a minimum near zero; beyond it the branch retraces the shifted copy of itself.
        dip = np.nonzero(
            (content[1:-1] < 5 * min_content) & (content[1:-1] <= content[:-2]) & (content[1:-1] < content[2:])
        )[0]
        if len(dip):
            n = min(n, int(dip[0]) + 2)
        # A closed loop comes back to the seed's Ω with the seed, or a copy of it shifted by
        # whole excitation periods (the same motion): cut it there.
        closed = False
        w, c = d["omega"][:n], d["coeffs"][:n]
        scale = np.max(np.abs(seed))
        far = np.nonzero(np.max(np.abs(c - seed), axis=(1, 2)) > 0.2 * scale)[0]
        cross = np.nonzero(np.sign(w[2:] - seed_omega) != np.sign(w[1:-1] - seed_omega))[0] + 1
        for i in cross[cross > (far[0] if len(far) else len(w))]:
            f = (seed_omega - w[i]) / (w[i + 1] - w[i])
            ci = c[i] + f * (c[i + 1] - c[i])
            if min(np.max(np.abs(ci - s_)) for s_ in _shifted_copies(seed, nu)) < 0.05 * scale:
                n, closed = int(i) + 1, True
                break
        d = {k: v[:n] for k, v in d.items()}
        d["content"] = content[:n]
        return d, closed

    def to_numpy(self) -> dict:
        """Per-point arrays (as `Branch.to_numpy`, plus `content`) of the genuine period-ν points.

        If the half continued downwards closes a loop (an isola, or a branch that returns to
        the doubling it was born at), the upward half retraces it and is dropped.
        """
        seed = np.asarray(self.seed_coeffs)
        a, closed = self._half(self.down, self.subharmonic, self.min_content, seed, self.seed_omega)
        b, closed_up = self._half(self.up, self.subharmonic, self.min_content, seed, self.seed_omega)
        if closed:
            return a
        if closed_up:
            return b
        out = {}
        for k in b:
            out[k] = np.concatenate([a[k][::-1], b[k][1:] if len(a[k]) else b[k]])
        return out

    def __len__(self) -> int:
        return len(self.to_numpy()["omega"])

    def bifurcations(self) -> list[tuple[str, float]]:
        """``(label, Ω)`` of the stability changes and folds along the genuine part."""
        d = self.to_numpy()
        out = []
        st, ds = d["stable"], d["domega_ds"]
        for i in range(1, len(st)):
            if np.sign(ds[i]) != np.sign(ds[i - 1]) and d["label"][i] == "fold":
                out.append(("fold", float(d["omega"][i])))
            elif st[i] != st[i - 1]:
                lab = d["label"][i] or d["label"][i - 1] or "stability change"
                out.append((lab, float(0.5 * (d["omega"][i] + d["omega"][i - 1]))))
        return out

    def unstable_ranges(self, saddles: bool = False) -> list[tuple[float, float]]:
        """Ω intervals of the unstable (by default: non-saddle) genuine points; see [`hypoidjax.unstable_ranges`][]."""
        d = self.to_numpy()
        if not len(d["omega"]):
            return []
        return unstable_ranges(d["omega"], d["stable"], d["multipliers"], saddles=saddles)

    def omega_range(self) -> tuple[float, float]:
        d = self.to_numpy()
        return (float(np.min(d["omega"])), float(np.max(d["omega"]))) if len(d["omega"]) else (np.nan, np.nan)


@eqx.filter_jit
def _tangent_record(system, y0, v0, omega, n_samples: int):
    """Variational solution ``p(t)`` (and the orbit) over one excitation period, n samples."""
    period = system.period(omega)
    ts = jnp.arange(n_samples) * (period / n_samples)
    sol = dfx.diffeqsolve(
        dfx.ODETerm(tangent_field(system, omega)),
        dfx.Dopri8(),
        t0=0.0,
        t1=period,
        dt0=period / 64,
        y0=(y0, v0),
        saveat=dfx.SaveAt(ts=ts),
        stepsize_controller=dfx.PIDController(rtol=1e-9, atol=1e-9),
        max_steps=100_000,
        throw=False,
    )
    return sol.ys[1]


def _shifted_copies(coeffs, nu: int) -> list[np.ndarray]:
    """The period-ν solution shifted by k = 0..ν-1 excitation periods (the same motion)."""
    coeffs = np.asarray(coeffs)
    r = np.arange(1, (coeffs.shape[0] - 1) // 2 + 1)
    out = []
    for k in range(nu):
        phi = 2 * np.pi * r * k / nu
        c = coeffs.copy()
        a, b = coeffs[1::2], coeffs[2::2]
        # x(t + kT) at phase θ = r w t: cos(rθ + φ) = cos φ cos - sin φ sin, ...
        c[1::2] = np.cos(phi)[:, None] * a + np.sin(phi)[:, None] * b
        c[2::2] = -np.sin(phi)[:, None] * a + np.cos(phi)[:, None] * b
        out.append(c)
    return out


def doubling_eigenfunction(
    system: AbstractSystem, hb: HarmonicBalance, coeffs, omega, n_harmonics: int, floquet_steps: int | None = None
):
    """Critical period-doubling mode of a period-1 solution as period-2 coefficients.

    Picks the monodromy eigenvalue with the most negative real part, integrates the variational
    equation from its (real) eigenvector over one period and extends it antiperiodically
    (``p(t+T) = -p(t)``) to ``2T``. Returns ``(coeffs (2R+1, ndof) of p, multiplier)``, with
    `p` scaled to unit RMS of DOF 0.
    """
    if hb.subharmonic != 1:
        raise ValueError(f"`doubling_eigenfunction`: expected a period-1 discretisation; got ν = {hb.subharmonic}.")
    mono = monodromy(system, hb, jnp.asarray(coeffs), jnp.asarray(omega, float), floquet_steps or hb.n_samples)
    mu, vecs = jnp.linalg.eig(mono)
    k = int(jnp.argmin(mu.real))
    v = jnp.real(vecs[:, k])
    v = v / jnp.linalg.norm(v)
    y0 = state_at(hb, coeffs, omega)
    n_half = 4 * n_harmonics
    ys = np.asarray(_tangent_record(system, y0, v, jnp.asarray(omega, float), n_half))
    q = ys[:, : system.ndof]
    samples = np.concatenate([q, -q], axis=0)  # over 2T: phase of Ω/2 from 0 to 2π
    c = np.stack([np.asarray(fit_samples(samples[:, j], n_harmonics).coeffs) for j in range(system.ndof)], axis=1)
    rms = np.sqrt(0.5 * np.sum(c[1:, 0] ** 2))
    return c / max(rms, 1e-300), complex(mu[k])


def _continue_both(system, omega, coeffs, nu, omega_min, omega_max, harmonics, min_content, **kw):
    common = dict(harmonics=harmonics, subharmonic=nu, start=coeffs, start_omega=float(omega), **kw)
    down = continuation(system, omega_min, omega_max, direction=-1, **common)
    up = continuation(system, omega_min, omega_max, direction=1, **common)
    return SubharmonicBranch(down, up, nu, float(omega), jnp.asarray(coeffs), min_content)


def _solve_genuine(system, omega, hb, seeds, min_content):
    """First converged HBM solution among `seeds` with sub-harmonic content ≥ `min_content`."""
    for seed in seeds:
        sol = solve_hbm(system, omega, hb, jnp.asarray(seed))
        if bool(sol.converged) and subharmonic_content(sol.coeffs, hb.subharmonic) >= min_content:
            return np.asarray(sol.coeffs)
    return None


def switch_at_period_doubling(
    system: AbstractSystem,
    branch: Branch,
    index: int,
    omega_min: float,
    omega_max: float,
    *,
    harmonics: int | None = None,
    amplitudes=(0.05, 0.1, 0.2, 0.4, 0.8),
    offsets=(0.0, 0.01, 0.02, 0.04),
    min_content: float = 0.02,
    **continuation_kw,
) -> SubharmonicBranch | None:
    """Period-2 branch born at the period doubling labelled at point `index` of a period-1 branch.

    **Arguments:**

    - `system`: the system `branch` was continued for; `branch`: a period-1
      [`hypoidjax.Branch`][]; `index`: a point labelled ``"period-doubling"`` (see
      [`hypoidjax.period_doubling_points`][]).
    - `omega_min`, `omega_max`: range of the period-2 continuation.
    - `harmonics`: R of the period-2 discretisation (harmonics of Ω/2); default ``2 R₁``, so
      that the period-1 content is resolved as well as on the original branch.
    - `amplitudes`: perturbation sizes ε (times the RMS of the period-1 solution) tried in turn.
    - `offsets`: Ω offsets into the unstable side of the doubling tried in turn (a
      supercritical doubling has its period-2 solutions there; subcritical ones are found
      by the continuation of the same seed).
    - `min_content`: a solution counts as period-2 when its `subharmonic_content` is at least this.
    - further keywords go to [`hypoidjax.continuation`][] (`step`, `max_points`, ...).

    **Returns:** a [`hypoidjax.SubharmonicBranch`][], or ``None`` if no seed converged to a
    genuine period-2 solution.
    """
    hb1 = branch.hb
    if hb1.subharmonic != 1:
        raise ValueError(
            f"`switch_at_period_doubling(branch=...)`: expected a period-1 branch; got ν = {hb1.subharmonic}."
        )
    n = int(branch.n_points)
    check_int("switch_at_period_doubling", "index", index, 1)
    if index >= n or BIFURCATION_LABELS[int(branch.label[index])] != "period-doubling":
        raise ValueError(
            f"`switch_at_period_doubling(index={index})`: expected a point labelled 'period-doubling'; "
            f"the branch's are {period_doubling_points(branch)}."
        )
    r2 = harmonics or 2 * hb1.n_harmonics
    # The unstable neighbour of the labelled pair (i-1, i) and the direction into the unstable side.
    j = index if not bool(branch.stable[index]) else index - 1
    k = index - 1 if j == index else index
    w_u, w_s = float(branch.omega[j]), float(branch.omega[k])
    side = np.sign(w_u - w_s) or 1.0
    hb2 = HarmonicBalance(r2, None, 2)
    for off in offsets:
        omega = w_u + side * off
        c1 = np.asarray(branch.coeffs[j])
        if off:
            sol1 = solve_hbm(system, omega, hb1, jnp.asarray(c1))
            if not bool(sol1.converged):
                continue
            c1 = np.asarray(sol1.coeffs)
        p, _ = doubling_eigenfunction(system, hb1, c1, omega, r2)
        base = embed_coeffs(c1, 1, 2, r2)
        scale = float(np.sqrt(0.5 * np.sum(c1[1:, 0] ** 2)))
        seeds = [base + s * eps * scale * p for eps in amplitudes for s in (1.0, -1.0)]
        c2 = _solve_genuine(system, omega, hb2, seeds, min_content)
        if c2 is not None and omega_min <= omega <= omega_max:
            return _continue_both(system, omega, c2, 2, omega_min, omega_max, r2, min_content, **continuation_kw)
    return None


def coeffs_from_record(y, samples_per_period: int, nu: int, n_harmonics: int, ndof: int):
    """Harmonic coefficients ``(2R+1, ndof)`` of the last ν excitation periods of dense samples.

    `y` holds states ``[q, q']`` sampled `samples_per_period` times per excitation period,
    starting at excitation phase 0 (as `SteadyState.y`); the fit uses harmonics of ``Ω/ν``.
    """
    y = np.asarray(y)
    m = nu * samples_per_period
    if y.shape[0] < m:
        raise ValueError(f"`coeffs_from_record`: need at least {m} samples (ν = {nu} periods); got {y.shape[0]}.")
    q = y[-m:, :ndof]
    return np.stack([np.asarray(fit_samples(q[:, j], n_harmonics).coeffs) for j in range(ndof)], axis=1)


def branch_from_state(
    system: AbstractSystem,
    omega: float,
    y,
    samples_per_period: int | None,
    nu: int,
    omega_min: float,
    omega_max: float,
    *,
    harmonics: int = 32,
    min_content: float = 0.02,
    **continuation_kw,
) -> SubharmonicBranch | None:
    """Period-ν branch through a recorded steady state at Ω.

    `y` is a [`hypoidjax.SteadyState`][] (then `samples_per_period` may be ``None``: its own
    is used) or its dense samples ``SteadyState.y`` with their `samples_per_period`.
    The last ν excitation periods of `y` are fitted with `harmonics` harmonics of ``Ω/ν``,
    polished by a period-ν HBM solve and continued both ways over ``[omega_min, omega_max]``.
    `samples_per_period` must be at least ``2 harmonics / ν + 1`` (the fit needs 2R+1 samples).
    Returns ``None`` if the HBM solve does not converge to a genuine period-ν motion (content
    below `min_content`: then the state was not period-ν, e.g. it was period-1 or chaotic).
    For ν = 1 the content test is skipped.
    """
    w = "branch_from_state"
    check_int(w, "nu", nu, 1)
    check_positive(w, "omega", omega)
    if not omega_min <= omega <= omega_max:
        raise ValueError(f"`{w}(omega={omega!r})`: expected a value in [{omega_min}, {omega_max}].")
    if isinstance(y, SteadyState):
        if samples_per_period not in (None, y.samples_per_period):
            raise ValueError(
                f"`{w}(samples_per_period={samples_per_period!r})`: the SteadyState has {y.samples_per_period}."
            )
        y, samples_per_period = y.y, y.samples_per_period
    elif samples_per_period is None:
        raise ValueError(f"`{w}(samples_per_period=None)`: expected an integer when `y` is an array of samples.")
    seed = coeffs_from_record(y, samples_per_period, nu, harmonics, system.ndof)
    hb = HarmonicBalance(harmonics, None, nu)
    c = _solve_genuine(system, omega, hb, [seed], min_content if nu > 1 else -1.0)
    if c is None:
        return None
    return _continue_both(system, omega, c, nu, omega_min, omega_max, harmonics, min_content, **continuation_kw)
