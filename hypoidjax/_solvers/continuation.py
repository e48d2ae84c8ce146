"""Pseudo-arclength continuation of harmonic-balance solutions in Ω (section 3.3.2).

The unknowns ``u = (X, Ω)`` (harmonic coefficients and frequency) follow the solution curve
``R(X, Ω) = 0``. Each step predicts along the unit tangent ``τ`` (the null vector of
``[∂R/∂X, ∂R/∂Ω]``, oriented by ``τ_prev · τ > 0``), ``u_pred = u + h τ``, and corrects with
a bordered Newton on the augmented system ``R(u) = 0, τ · (u - u_pred) = 0``. The step
``h`` grows after easy corrections, shrinks after hard ones, and halves after a failure;
below `min_step` the branch ends with a result code, keeping every converged point. Folds
(turning points) are where ``dΩ/ds`` changes sign. Every accepted point gets its Floquet
multipliers. The whole loop is one compiled ``lax.while_loop`` over fixed-size buffers.
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Complex, Float, Int

from .._fourier import basis
from .._results import RESULTS
from .._system import AbstractSystem
from .._validation import check_int
from . import floquet as _floquet
from .floquet import default_floquet_steps, monodromy, sorted_multipliers
from .hbm import HarmonicBalance, signal_statistics, solve_hbm


FORMULATIONS = ("auto", "full", "condensed")


#: Bifurcation labels stored per point (the change between point i-1 and i).
BIFURCATION_LABELS = ("", "fold", "period-doubling", "neimark-sacker")
NO_BIFURCATION, FOLD, PERIOD_DOUBLING, NEIMARK_SACKER = range(4)


class Branch(eqx.Module):
    """A continued branch of periodic solutions; rows ``i < n_points`` are valid, in order.

    Per point: `omega` (Ω), `coeffs` ``(2R+1, ndof)`` (all DOFs, whatever the discretisation's
    unknowns), `unknowns` (the flattened Newton unknowns ``x`` of `hb`, for restarts), `mean`, `rms` (of the output DOF minus
    its mean), `xmax`, `xmin`, `multipliers` (Floquet, largest modulus first), `stable`,
    `label` (index into `BIFURCATION_LABELS`: the stability change between this point and the
    previous one), `iterations` (Newton), `converged`, `valid`, and `domega_ds` (tangent's Ω
    component). `result` says how the branch ended.
    """

    omega: Float[Array, " P"]
    coeffs: Float[Array, "P ncoeff ndof"]
    unknowns: Float[Array, "P N"]
    mean: Float[Array, " P"]
    rms: Float[Array, " P"]
    xmax: Float[Array, " P"]
    xmin: Float[Array, " P"]
    multipliers: Complex[Array, "P m"]
    stable: Bool[Array, " P"]
    label: Int[Array, " P"]
    iterations: Int[Array, " P"]
    valid: Bool[Array, " P"]
    domega_ds: Float[Array, " P"]
    n_points: Int[Array, ""]
    result: RESULTS
    hb: eqx.Module
    dof: int = eqx.field(static=True, default=0)

    @property
    def converged(self) -> Bool[Array, " P"]:
        """Per point: converged. Only converged points are ever stored, so this is `valid`."""
        return self.valid

    def __len__(self) -> int:
        return int(self.n_points)

    @property
    def ok(self) -> bool:
        """Whether the branch ended successfully (it left the frequency range)."""
        return bool(self.result == RESULTS.successful)

    def result_message(self) -> str:
        """``"successful"`` or the message of the code the branch ended with."""
        return "successful" if self.ok else str(self.result).split("<", 1)[-1].rstrip(">")

    def to_numpy(self) -> dict:
        """The valid points as NumPy arrays (and `label` as strings)."""
        n = int(self.n_points)
        out = {
            k: np.asarray(getattr(self, k))[:n]
            for k in ("omega", "mean", "rms", "xmax", "xmin", "stable", "iterations", "converged", "domega_ds")
        }
        out["coeffs"] = np.asarray(self.coeffs)[:n]
        out["multipliers"] = np.asarray(self.multipliers)[:n]
        out["label"] = np.array([BIFURCATION_LABELS[i] for i in np.asarray(self.label)[:n]], dtype=object)
        return out

    def bifurcations(self) -> list[tuple[int, str, float]]:
        """``(index, label, Ω)`` for every labelled point, in branch order."""
        d = self.to_numpy()
        return [(i, lab, float(d["omega"][i])) for i, lab in enumerate(d["label"]) if lab]

    def turning_points(self, merge_tol: float = 2e-3) -> list[float]:
        """Ω at the folds (where dΩ/ds changes sign), in branch order, interpolated.

        At the sharp corners that impacts make, truncation error can add a pair of
        opposite folds a fraction of `merge_tol` apart (a microscopic 'Z' in the branch);
        consecutive folds closer than `merge_tol` in Ω cancel in pairs. ``merge_tol=0`` gives
        every sign change.
        """
        d = self.to_numpy()
        s = d["domega_ds"]
        folds: list[float] = []
        for i in np.nonzero(np.sign(s[1:]) != np.sign(s[:-1]))[0]:
            a, b = s[i], s[i + 1]
            f = a / (a - b)
            w = float(d["omega"][i] + f * (d["omega"][i + 1] - d["omega"][i]))
            if folds and abs(w - folds[-1]) < merge_tol:
                folds.pop()
            else:
                folds.append(w)
        return folds

    def time_series(self, i: int, n_time: int = 512, n_periods: int = 1):
        """``(t, q)`` of point `i` over `n_periods` response periods ``2πν/Ω``."""
        omega = float(self.omega[i])
        w = omega / self.hb.subharmonic
        t = np.linspace(0.0, n_periods * 2 * np.pi / w, n_time * n_periods, endpoint=False)
        q = basis(jnp.asarray(w * t), self.hb.n_harmonics) @ self.coeffs[i]
        return t, np.asarray(q)

    def physical(self, scales) -> dict:
        """Frequencies in Hz and displacements in µm, given [`hypoidjax.DimensionalScales`][]."""
        d = self.to_numpy()
        out = {"frequency_hz": np.asarray(scales.omega_to_hz(d["omega"]))}
        for k in ("mean", "rms", "xmax", "xmin"):
            out[f"{k}_um"] = np.asarray(scales.x_to_um(d[k]))
        out["stable"] = d["stable"]
        return out


class _Options(eqx.Module):
    max_points: int = eqx.field(static=True)
    newton_steps: int = eqx.field(static=True)
    floquet_steps: int = eqx.field(static=True)
    stability: bool = eqx.field(static=True)
    damped_start: bool = eqx.field(static=True)
    dof: int = eqx.field(static=True)
    step: Array
    min_step: Array
    max_step: Array
    tol: Array
    stable_tol: Array
    cos_max_turn: Array


def _tangent(jx, jw, t_prev):
    """Unit null vector of ``[∂R/∂X, ∂R/∂Ω]`` bordered by the previous tangent."""
    a = jnp.concatenate([jnp.concatenate([jx, jw[:, None]], axis=1), t_prev[None, :]], axis=0)
    rhs = jnp.zeros(a.shape[0]).at[-1].set(1.0)
    t = jnp.linalg.solve(a, rhs)
    return t / jnp.linalg.norm(t)


def _bordered_newton(system, hb, shape, u_pred, tau, tol, max_steps):
    """Newton on ``R(u) = 0, τ·(u - u_pred) = 0`` with the structured AFT Jacobian.

    Returns ``(u, iterations, converged, ∂R/∂X, ∂R/∂Ω)`` with the Jacobian at the final `u`
    (for the tangent); converged means the final residual max-norm is below `tol`.
    """

    def split(u):
        return u[:-1].reshape(shape), u[-1]

    def cond(c):
        _, k, done = c
        return (k < max_steps) & ~done

    def body(c):
        u, k, _ = c
        x, w = split(u)
        r, jx, jw = hb.linearise(system, x, w)
        a = jnp.concatenate([jnp.concatenate([jx, jw[:, None]], axis=1), tau[None, :]], axis=0)
        g = jnp.concatenate([r, jnp.dot(tau, u - u_pred)[None]])
        du = -jnp.linalg.solve(a, g)
        u_new = u + du
        small = jnp.max(jnp.abs(du)) < 1e-9 * (1 + jnp.max(jnp.abs(u_new)))
        return u_new, k + 1, small | (jnp.max(jnp.abs(r)) < 0.01 * tol)

    u, k, _ = jax.lax.while_loop(cond, body, (u_pred, jnp.asarray(0), jnp.asarray(False)))
    x, w = split(u)
    r, jx, jw = hb.linearise(system, x, w)
    rnorm = jnp.max(jnp.abs(r))
    ok = jnp.isfinite(rnorm) & (rnorm < tol) & jnp.all(jnp.isfinite(u))
    return u, k, ok, jx, jw


def _multipliers(system, mono):
    """Floquet multipliers, largest modulus first, without the neutral rigid-mode pairs."""
    fn = getattr(_floquet, "system_multipliers", None)
    return sorted_multipliers(mono) if fn is None else fn(system, mono)


def _point_multipliers(system, hb, u, shape, floquet_steps):
    x, w = u[:-1].reshape(shape), u[-1]
    mono = monodromy(system, hb, hb.full_coeffs(system, x, w), w, floquet_steps)
    return _multipliers(system, mono)


@eqx.filter_jit
def _continue(system, hb, omega_min, omega_max, omega_start, x0, direction, opts: _Options):
    """The compiled loop. Point 0 is solved by the same bordered Newton with the border
    ``τ = ±e_Ω`` (which pins Ω = `omega_start`), so one traced corrector serves every point."""
    shape = x0.shape
    nu = x0.size + 1
    p = opts.max_points
    if opts.damped_start:
        x0 = hb.reduce_coeffs(system, solve_hbm(system, omega_start, hb, x0, atol=0.1 * opts.tol).coeffs, omega_start)
    u_start = jnp.concatenate([x0.ravel(), omega_start[None]])
    n_mu = jax.eval_shape(lambda u: _point_multipliers(system, hb, u, shape, opts.floquet_steps), u_start).shape[0]

    def multipliers(u):
        if not opts.stability:
            return jnp.full(n_mu, jnp.nan + 0j)
        return _point_multipliers(system, hb, u, shape, opts.floquet_steps)

    bufs = dict(
        u=jnp.zeros((p, nu)),
        mu=jnp.zeros((p, n_mu), complex),
        it=jnp.zeros(p, int),
        ds=jnp.zeros(p),
    )
    e_omega = jnp.zeros(nu).at[-1].set(direction)
    init = (jnp.asarray(0), u_start, e_omega, jnp.zeros(()), jnp.asarray(False), RESULTS.successful, bufs)

    def cond(state):
        return ~state[4]

    def body(state):
        i, u, tau, h, _, result, bufs = state
        first = i == 0
        u_pred = u + h * tau
        u_new, iters, converged, jx, jw = _bordered_newton(
            system,
            hb,
            shape,
            u_pred,
            tau,
            opts.tol,
            jnp.where(first, jnp.maximum(30, opts.newton_steps), opts.newton_steps),
        )
        tau_new = _tangent(jx, jw, tau)
        ok = converged & (first | (jnp.dot(tau_new, tau) > opts.cos_max_turn))

        def accept(_):
            new_bufs = dict(
                u=bufs["u"].at[i].set(u_new),
                mu=bufs["mu"].at[i].set(multipliers(u_new)),
                it=bufs["it"].at[i].set(iters),
                ds=bufs["ds"].at[i].set(tau_new[-1]),
            )
            grow = jnp.where(iters <= 3, 1.6, jnp.where(iters >= 7, 0.6, 1.0))
            h_new = jnp.where(first, opts.step, jnp.clip(h * grow, opts.min_step, opts.max_step))
            w = u_new[-1]
            left = ~first & ((w > omega_max) | (w < omega_min))
            full = i + 1 >= p
            done = left | full
            res = RESULTS.where(full & ~left, RESULTS.max_branch_points, RESULTS.successful)
            return i + 1, u_new, tau_new, h_new, done, res, new_bufs

        def reject(_):
            h_new = 0.5 * h
            done = first | (h_new < opts.min_step)
            res = RESULTS.where(
                first,
                RESULTS.start_failed,
                RESULTS.where(done, RESULTS.continuation_step_too_small, RESULTS.successful),
            )
            return i, u, tau, h_new, done, res, bufs

        return jax.lax.cond(ok, accept, reject, None)

    n, _, _, _, _, result, bufs = jax.lax.while_loop(cond, body, init)
    return n, result, bufs


def _labels(stable, mu, ds, valid):
    sign_change = (jnp.sign(ds[1:]) != jnp.sign(ds[:-1])) & valid[1:]
    stab_change = (stable[1:] != stable[:-1]) & valid[1:]
    unstable_lead = jnp.where(stable[1:, None], mu[:-1], mu[1:])[:, 0]
    is_complex = jnp.abs(unstable_lead.imag) > 1e-6 * jnp.abs(unstable_lead)
    kind = jnp.where(is_complex, NEIMARK_SACKER, jnp.where(unstable_lead.real < 0, PERIOD_DOUBLING, FOLD))
    lab = jnp.where(sign_change, FOLD, jnp.where(stab_change, kind, NO_BIFURCATION))
    return jnp.concatenate([jnp.zeros(1, int), lab])


@eqx.filter_jit
def _postprocess(system, hb, n, bufs, result, shape, opts: _Options):
    p = opts.max_points
    valid = jnp.arange(p) < n
    u = bufs["u"]
    coeffs = jax.vmap(lambda x, w: hb.full_coeffs(system, x.reshape(shape), w))(u[:, :-1], u[:, -1])
    stats = jax.vmap(lambda c: signal_statistics(hb, c, opts.dof))(coeffs)
    mu = bufs["mu"]
    stable = jnp.where(opts.stability, jnp.abs(mu[:, 0]) <= 1 + opts.stable_tol, False) & valid
    label = jnp.where(valid, _labels(stable, mu, bufs["ds"], valid), 0)
    return Branch(
        omega=u[:, -1],
        coeffs=coeffs,
        unknowns=u[:, :-1],
        mean=stats[0],
        rms=stats[1],
        xmax=stats[2],
        xmin=stats[3],
        multipliers=mu,
        stable=stable,
        label=label,
        iterations=bufs["it"],
        valid=valid,
        domega_ds=bufs["ds"],
        n_points=n,
        result=result,
        hb=hb,
        dof=opts.dof,
    )


def _discretisation(system, hb, formulation, harmonics, samples, subharmonic):
    """The discretisation object `continuation` works with (see its `hb`, `formulation`)."""
    if formulation not in FORMULATIONS:
        raise ValueError(f"`continuation(formulation={formulation!r})`: expected one of {FORMULATIONS}.")
    if hb is not None:
        return hb
    if formulation == "auto":
        formulation = "condensed" if system.structure() is not None else "full"
    if formulation == "condensed":
        try:
            from .condensed import CondensedHarmonicBalance
        except ImportError as err:
            raise ValueError(
                '`continuation(formulation="condensed")`: the condensed harmonic balance is not available '
                f"({err}); use formulation=\"full\"."
            ) from None
        return CondensedHarmonicBalance(harmonics, samples, subharmonic)
    return HarmonicBalance(harmonics, samples, subharmonic)


def _start_unknowns(system, hb, start, omega):
    """The start unknowns from `start` (all DOFs' coefficients or the unknowns themselves)."""
    shape = tuple(hb.unknown_shape(system))
    if start is None:
        x0 = jnp.asarray(hb.initial_coeffs(system), float)
        return x0.reshape(shape)
    x0 = jnp.asarray(start, float)
    full = (hb.ncoeff, system.ndof)
    if x0.shape == shape:
        return x0
    if x0.shape == full:
        return jnp.asarray(hb.reduce_coeffs(system, x0, jnp.asarray(omega)), float).reshape(shape)
    raise ValueError(
        f"`continuation(start=...)` has shape {x0.shape}; expected all DOFs' coefficients {full} "
        f"or the unknowns {shape}."
    )


def continuation(
    system: AbstractSystem,
    omega_min: float,
    omega_max: float,
    *,
    harmonics: int = 16,
    samples: int | None = None,
    subharmonic: int = 1,
    hb=None,
    formulation: str = "auto",
    start=None,
    start_omega: float | None = None,
    direction: int = 1,
    step: float = 0.02,
    min_step: float = 1e-6,
    max_step: float = 0.1,
    max_points: int = 2000,
    newton_steps: int = 12,
    tol: float = 1e-8,
    stability: bool = True,
    floquet_steps: int | None = None,
    stable_tol: float = 1e-6,
    max_turn_deg: float = 35.0,
    dof: int = 0,
    damped_start: bool = False,
    throw: bool = False,
) -> Branch:
    """Continue the periodic solutions of `system` in Ω over ``[omega_min, omega_max]``.

    **Arguments:**

    - `system`: any [`hypoidjax.AbstractSystem`][].
    - `omega_min`, `omega_max`: the frequency range (dimensionless for the gear pair).
    - `harmonics`, `samples`, `subharmonic`: R, n and ν of the discretisation.
    - `hb`: any discretisation object (the protocol of [`hypoidjax.HarmonicBalance`][]);
      overrides `harmonics`, `samples`, `subharmonic` and `formulation`.
    - `formulation`: ``"full"`` ([`hypoidjax.HarmonicBalance`][] on all DOFs),
      ``"condensed"`` (`CondensedHarmonicBalance`, the harmonics of the nonlinear
      coordinates only) or ``"auto"``: condensed when ``system.structure()`` is not ``None``.
    - `start`: start coefficients, either all DOFs' ``(2R+1, ndof)`` or the discretisation's
      unknowns; default ``hb.initial_coeffs(system)``, the reference state (the first Newton
      step from it is the linearised HBM solution).
    - `start_omega`: where the branch starts (default: `omega_min` for `direction` +1,
      `omega_max` for -1). With `start` this continues from any known solution, e.g. a
      period-2ν solution found by branch switching or from a time-integration state.
    - `direction`: +1 goes up in Ω from the start, -1 goes down.
    - `step`, `min_step`, `max_step`: arclength step control in the ``(X, Ω)`` space.
    - `max_points`: buffer size; the branch ends with ``RESULTS.max_branch_points`` if full.
    - `newton_steps`, `tol`: corrector iterations and max-norm residual tolerance.
    - `stability`, `floquet_steps`, `stable_tol`: Floquet multipliers at every point.
    - `max_turn_deg`: steps turning the tangent by more than this are retried smaller
      (guards against branch jumping).
    - `damped_start`: solve the start point with [`hypoidjax.solve_hbm`][] (optimistix Newton
      with a Levenberg-Marquardt fallback) instead of plain Newton; costs compile time, and the
      default linear start converges with plain Newton.
    - `dof`: the DOF whose mean/RMS/max/min are stored (the gear pair has one).
    - `throw`: raise if the branch did not end successfully (default: report `result`).

    **Returns:** a [`hypoidjax.Branch`][].
    """
    w = "continuation"
    hb = _discretisation(system, hb, formulation, harmonics, samples, subharmonic)
    lo, hi = float(omega_min), float(omega_max)
    if not (np.isfinite(lo) and np.isfinite(hi)) or lo <= 0 or hi <= lo:
        raise ValueError(
            f"`{w}(omega_min={omega_min!r}, omega_max={omega_max!r})`: expected a finite range "
            "0 < omega_min < omega_max."
        )
    if direction not in (1, -1):
        raise ValueError(f"`{w}(direction={direction!r})`: expected +1 or -1.")
    check_int(w, "max_points", max_points, 2)
    check_int(w, "newton_steps", newton_steps, 1)
    if not (0 < min_step <= step <= max_step):
        raise ValueError(
            f"`{w}(step={step!r}, min_step={min_step!r}, max_step={max_step!r})`: expected "
            "0 < min_step <= step <= max_step."
        )
    if not 0 <= dof < system.ndof:
        raise ValueError(f"`{w}(dof={dof!r})`: expected 0 <= dof < ndof = {system.ndof}.")
    if start_omega is None:
        start_omega = lo if direction > 0 else hi
    if not lo <= float(start_omega) <= hi:
        raise ValueError(f"`{w}(start_omega={start_omega!r})`: expected a value in [{lo}, {hi}].")
    x0 = _start_unknowns(system, hb, start, float(start_omega))
    opts = _Options(
        max_points=max_points,
        newton_steps=newton_steps,
        floquet_steps=floquet_steps or default_floquet_steps(hb),
        stability=stability,
        damped_start=damped_start,
        dof=dof,
        step=jnp.asarray(step, float),
        min_step=jnp.asarray(min_step, float),
        max_step=jnp.asarray(max_step, float),
        tol=jnp.asarray(tol, float),
        stable_tol=jnp.asarray(stable_tol, float),
        cos_max_turn=jnp.asarray(np.cos(np.deg2rad(max_turn_deg)), float),
    )
    lo_a, hi_a, st_a = jnp.asarray(lo), jnp.asarray(hi), jnp.asarray(float(start_omega))
    n, result, bufs = _continue(system, hb, lo_a, hi_a, st_a, x0, jnp.asarray(float(direction)), opts)
    branch = _postprocess(system, hb, n, bufs, result, x0.shape, opts)
    if throw:
        branch = branch.result.error_if(branch, branch.result != RESULTS.successful)
    return branch
