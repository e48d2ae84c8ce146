"""Gradient-based design with optax against nonlinear response measures.

The free parameters are leaves of the system selected by ``where(system) -> tuple of leaves``
(as for `eqx.tree_at`), each within bounds. An objective returns its value, its gradient with
respect to the system (from the implicit sensitivities of [`hypoidjax.solve_periodic`][] and
friends), whether every solve converged, and the start data for the next call (the previous
optimum's solutions), so each iteration re-uses the last branch.

Two methods. The default is projected gradient descent in the box scaled to ``[0, 1]`` with
a backtracking (Armijo) line search: a step is taken only if it lowers the objective by a
fraction of the decrease the gradient predicts, so the iterates descend monotonically, steps
that leave the box are projected onto it (an optimum on a bound is reached exactly), and it
stops on a small projected gradient or a step below `xtol`. This suits band-peak objectives,
which are Lipschitz but not smooth: their minimum often sits where the response changes
character (a jump or a contact loss appears), a kink that no fixed step size resolves.
With an optax `optimiser` the parameters are instead ``p = lo + (hi - lo) σ(z)`` (the
logistic σ) and optax steps in ``z``. In both, a failed solve is recorded in the history and
its step is retried smaller; it is never used as an objective value.
"""

from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._results import RESULTS
from .._solvers.continuation import continuation
from .._system import AbstractSystem
from .sensitivity import nondifferentiable, response, solve_periodic


if TYPE_CHECKING:  # optax is the caller's: importing it costs every process 0.06 s
    import optax


class Evaluation(eqx.Module):
    """One objective evaluation: `value`, `grads` (like the system), `ok`, `start` (for the next call), `info`."""

    value: float
    grads: AbstractSystem
    ok: bool
    start: object
    info: dict


class DesignResult(eqx.Module):
    """Outcome of [`hypoidjax.optimise_design`][].

    - `system`: the best design found (converged objective); `params`: its free parameters.
    - `value`: its objective (response plus penalty); `initial_value`: the start's.
    - `history`: one dict per objective call (``iteration, params..., objective, response,
      penalty, grad_norm, ok, step_scale``, and for the line search ``accepted``: the trial was
      taken); `n_evaluations`: objective calls (line-search trials included); `message`.
    """

    system: AbstractSystem
    params: np.ndarray
    value: float
    initial_value: float
    history: list
    n_evaluations: int
    message: str


def to_unconstrained(p, lower, upper):
    """``z`` with ``lower + (upper - lower) σ(z) = p`` (``p`` strictly inside the bounds)."""
    s = (jnp.asarray(p, float) - lower) / (upper - lower)
    return jnp.log(s) - jnp.log1p(-s)


def from_unconstrained(z, lower, upper):
    """``lower + (upper - lower) σ(z)``: the bounded parameters."""
    return lower + (upper - lower) * jax.nn.sigmoid(z)


def _set(system, where, values):
    leaves = where(system)
    if isinstance(leaves, (tuple, list)):
        new = tuple(jnp.broadcast_to(values[k], jnp.shape(leaf)).astype(float) for k, leaf in enumerate(leaves))
        return eqx.tree_at(lambda s: tuple(where(s)), system, new)
    return eqx.tree_at(where, system, jnp.broadcast_to(values[0], jnp.shape(leaves)).astype(float))


def _get(system, where) -> np.ndarray:
    leaves = where(system)
    leaves = leaves if isinstance(leaves, (tuple, list)) else (leaves,)
    return np.array([float(np.mean(np.asarray(leaf))) for leaf in leaves])


def _leaf_grads(grads, where, n: int):
    """``∂y/∂p_k`` for the scalar parameters broadcast into the leaves `where(grads)` (None is 0)."""
    leaves = where(grads)
    leaves = leaves if isinstance(leaves, (tuple, list)) else (leaves,)
    return jnp.asarray([0.0 if g is None else float(jnp.sum(g)) for g in leaves][:n])


def design_system(system: AbstractSystem, where: Callable, values) -> AbstractSystem:
    """`system` with the leaves `where(system)` set to `values` (one value per leaf, broadcast)."""
    return _set(system, where, jnp.asarray(values, float))


def optimise_design(
    objective: Callable,
    system: AbstractSystem,
    where: Callable,
    lower: Sequence[float],
    upper: Sequence[float],
    *,
    start=None,
    optimiser: "optax.GradientTransformation | None" = None,
    steps: int = 30,
    penalty: Callable | None = None,
    tol: float = 1e-6,
    gtol: float = 1e-6,
    max_failures: int = 4,
    names: Sequence[str] | None = None,
    xtol: float = 1e-3,
    initial_step: float = 0.25,
    max_backtracks: int = 8,
) -> DesignResult:
    """Minimise ``objective(system) + penalty(params)`` over the bounded leaves `where(system)`.

    **Arguments:**

    - `objective`: ``(system, start) -> Evaluation`` (see [`hypoidjax.band_peak_objective`][]).
    - `system`: the initial design; `where`: ``system -> leaf or tuple of leaves``.
    - `lower`, `upper`: one bound per leaf (the initial values must lie strictly inside).
    - `start`: start data for the first objective call (e.g. a branch); then each call gets
      the previous converged call's `start`.
    - `optimiser`: ``None`` (default) for the projected line search in the box scaled to
      ``[0, 1]`` (module docstring), or an optax transformation stepping in the logistic
      coordinates.
    - `steps`: iterations (line search: accepted steps); `tol`: stop when the objective
      changes by less than `tol` (relative) over two iterations; `gtol`: stop when the
      gradient norm falls below `gtol` (line search: the projected gradient in the scaled box;
      optax: the gradient in the logistic coordinates).
    - `penalty`: optional ``params -> scalar`` cost added to the objective (a JAX function).
    - `max_failures`: consecutive failed evaluations before giving up (optax path).
    - `names`: parameter names for the history (default ``p0, p1, ...``).
    - `xtol`: line search: stop when the accepted step, or the trial step after
      `max_backtracks` halvings, moves the scaled parameters by less than `xtol` (max-norm).
    - `initial_step`: line search: the first trial step's length in the scaled box (max-norm);
      later iterations start from twice the last accepted step.

    **Returns:** a [`hypoidjax.DesignResult`][].
    """
    lo = jnp.asarray(lower, float)
    hi = jnp.asarray(upper, float)
    p0 = _get(system, where)
    if lo.shape != p0.shape or hi.shape != p0.shape:
        raise ValueError(
            f"`optimise_design(lower=..., upper=...)`: expected {p0.size} bounds each (one per leaf), "
            f"got {lo.size} and {hi.size}"
        )
    if not np.all((np.asarray(lo) < p0) & (p0 < np.asarray(hi))):
        raise ValueError(
            f"`optimise_design`: initial parameters {p0.tolist()} must lie strictly inside "
            f"lower={np.asarray(lo).tolist()} and upper={np.asarray(hi).tolist()}"
        )
    names = list(names) if names is not None else [f"p{k}" for k in range(p0.size)]
    pen = penalty if penalty is not None else (lambda p: jnp.zeros(()))
    pen_vg = jax.jit(jax.value_and_grad(lambda p: pen(p)))
    if optimiser is None:
        return _line_search(
            objective,
            system,
            where,
            np.asarray(lo),
            np.asarray(hi),
            p0,
            start,
            pen_vg,
            names,
            steps=steps,
            tol=tol,
            gtol=gtol,
            xtol=xtol,
            initial_step=initial_step,
            max_backtracks=max_backtracks,
        )
    opt = optimiser
    to_sys = lambda z: _set(system, where, from_unconstrained(z, lo, hi))
    last_grad = None

    z = to_unconstrained(jnp.asarray(p0), lo, hi)
    state = opt.init(z)
    history, scale, fails, n_eval = [], 1.0, 0, 0
    best = None
    good_z, good_state, good_start = z, state, start
    message = f"stopped after {steps} iterations"
    for it in range(steps):
        sys_z = to_sys(z)
        ev = objective(sys_z, good_start)
        n_eval += 1
        params = np.asarray(from_unconstrained(z, lo, hi))
        row = {"iteration": it, **{n: float(v) for n, v in zip(names, params)}, "step_scale": scale}
        if not ev.ok:
            fails += 1
            history.append(
                {
                    **row,
                    "objective": float("nan"),
                    "response": float("nan"),
                    "penalty": float("nan"),
                    "grad_norm": float("nan"),
                    "ok": False,
                }
            )
            if fails > max_failures:
                message = f"gave up after {fails} consecutive failed evaluations"
                break
            scale *= 0.5
            z, state = good_z, good_state
            if last_grad is not None:
                updates, _ = opt.update(last_grad, state, z)
                z = z + scale * updates
            continue
        fails = 0
        pval, pgrad = pen_vg(jnp.asarray(params))
        dp_dz = (hi - lo) * jax.nn.sigmoid(z) * (1 - jax.nn.sigmoid(z))
        gz = (_leaf_grads(ev.grads, where, params.size) + pgrad) * dp_dz
        value = float(ev.value) + float(pval)
        history.append(
            {
                **row,
                "objective": value,
                "response": float(ev.value),
                "penalty": float(pval),
                "grad_norm": float(jnp.linalg.norm(gz)),
                "ok": True,
            }
        )
        if best is None or value < best[0]:
            best = (value, params, sys_z)
        good_z, good_state, good_start, last_grad = z, state, ev.start, gz
        if float(jnp.linalg.norm(gz)) < gtol:
            message = f"converged: gradient norm below {gtol:g}"
            break
        updates, state = opt.update(gz, state, z)
        z = z + scale * updates
        ok_hist = [h["objective"] for h in history if h["ok"]]
        if len(ok_hist) >= 3 and max(abs(ok_hist[-1] - ok_hist[-2]), abs(ok_hist[-2] - ok_hist[-3])) <= tol * abs(
            ok_hist[-1]
        ):
            message = f"converged: objective changed by < {tol:g} (relative) over two iterations"
            break
    if best is None:
        return DesignResult(system, p0, float("nan"), float("nan"), history, n_eval, "no converged evaluation")
    initial = next((h["objective"] for h in history if h["ok"] and h["iteration"] == 0), float("nan"))
    return DesignResult(best[2], best[1], best[0], initial, history, n_eval, message)


def _line_search(
    objective, system, where, lo, hi, p0, start, pen_vg, names, *, steps, tol, gtol, xtol, initial_step, max_backtracks
):
    """Projected gradient descent with Armijo backtracking in ``u = (p - lo)/(hi - lo) ∈ [0, 1]``."""
    span = hi - lo
    history: list = []
    n_eval = 0

    def evaluate(u, it, alpha, cur_start):
        nonlocal n_eval
        params = lo + span * u
        ev = objective(_set(system, where, jnp.asarray(params)), cur_start)
        n_eval += 1
        row = {"iteration": it, **{n: float(v) for n, v in zip(names, params)}, "step_scale": alpha}
        if not ev.ok:
            history.append(
                {**row, "objective": np.nan, "response": np.nan, "penalty": np.nan, "grad_norm": np.nan}
                | {"ok": False, "accepted": False}
            )
            return None
        pval, pgrad = pen_vg(jnp.asarray(params))
        g_u = (np.asarray(_leaf_grads(ev.grads, where, params.size)) + np.asarray(pgrad)) * span
        value = float(ev.value) + float(pval)
        pg = np.clip(u - g_u, 0.0, 1.0) - u  # projected gradient step of unit length
        history.append(
            {**row, "objective": value, "response": float(ev.value), "penalty": float(pval)}
            | {"grad_norm": float(np.max(np.abs(pg))), "ok": True, "accepted": False}
        )
        return value, g_u, pg, ev.start, len(history) - 1

    u = (np.asarray(p0, float) - lo) / span
    cur = evaluate(u, 0, 0.0, start)
    if cur is None:
        return DesignResult(system, p0, float("nan"), float("nan"), history, n_eval, "initial evaluation failed")
    history[cur[4]]["accepted"] = True
    initial = cur[0]
    step = initial_step
    message = f"stopped after {steps} iterations"
    values = [initial]
    for it in range(1, steps + 1):
        value, g_u, pg, cur_start, _ = cur
        if np.max(np.abs(pg)) < gtol:
            message = f"converged: projected gradient below {gtol:g}"
            break
        gmax = float(np.max(np.abs(g_u)))
        alpha = step / gmax
        taken = None
        for _ in range(max_backtracks + 1):
            trial_u = np.clip(u - alpha * g_u, 0.0, 1.0)
            d = trial_u - u
            if np.max(np.abs(d)) < 0.1 * xtol:
                break
            trial = evaluate(trial_u, it, float(alpha * gmax), cur_start)
            if trial is not None and trial[0] <= value + 1e-4 * float(g_u @ d):
                taken = (trial_u, trial, float(np.max(np.abs(d))))
                break
            alpha *= 0.5
        if taken is None:
            message = f"converged: no descent step longer than {xtol:g} (scaled) lowers the objective"
            break
        u, cur, moved = taken
        history[cur[4]]["accepted"] = True
        values.append(cur[0])
        step = min(2.0 * moved, 1.0)
        if moved < xtol:
            message = f"converged: step below {xtol:g} (scaled)"
            break
        if len(values) >= 3 and max(abs(values[-1] - values[-2]), abs(values[-2] - values[-3])) <= tol * abs(
            values[-1]
        ):
            message = f"converged: objective changed by < {tol:g} (relative) over two iterations"
            break
    params = lo + span * u
    return DesignResult(_set(system, where, jnp.asarray(params)), params, cur[0], initial, history, n_eval, message)


def differentiable_objective(fn: Callable) -> Callable:
    """An objective for [`hypoidjax.optimise_design`][] from a pure JAX function.

    `fn`: ``(system, start) -> (value, (ok, next_start))``, built from the differentiable solves
    (e.g. [`hypoidjax.solve_periodic`][]); compiled once, its gradient by reverse mode.
    """

    @eqx.filter_jit
    def value_grad(system, start):
        return eqx.filter_value_and_grad(fn, has_aux=True)(system, start)

    def objective(system: AbstractSystem, start=None) -> Evaluation:
        (value, (ok, nxt)), grads = value_grad(system, start)
        ok = bool(ok) and bool(jnp.isfinite(value))
        return Evaluation(float(value), grads, ok, nxt if ok else start, {})

    return objective


def grid_search(
    objective: Callable,
    system: AbstractSystem,
    where: Callable,
    grid: np.ndarray,
    *,
    start=None,
    penalty: Callable | None = None,
) -> dict:
    """The objective (plus penalty) at every row of `grid` ``(G, n_params)``; the reference for a design.

    **Returns** ``{"values": (G,) (NaN where a solve failed), "best_params", "best_value", "n_evaluations"}``.
    """
    grid = np.atleast_2d(np.asarray(grid, float))
    pen = penalty if penalty is not None else (lambda p: 0.0)
    vals = np.full(grid.shape[0], np.nan)
    for g, row in enumerate(grid):
        ev = objective(_set(system, where, jnp.asarray(row)), start)
        if ev.ok:
            vals[g] = float(ev.value) + float(pen(jnp.asarray(row)))
    if np.all(np.isnan(vals)):
        return {"values": vals, "best_params": None, "best_value": float("nan"), "n_evaluations": grid.shape[0]}
    k = int(np.nanargmin(vals))
    return {"values": vals, "best_params": grid[k], "best_value": float(vals[k]), "n_evaluations": grid.shape[0]}


@eqx.filter_jit
def _point_value_grad(system, hb, x0, omega, measure, dof, observable, system_map=None):
    def f(d):
        s = d if system_map is None else system_map(d)
        sol = solve_periodic(s, omega, hb, x0)
        return response(s, hb, sol.unknowns, sol.omega, measure, dof=dof, observable=observable), sol

    (v, sol), g = eqx.filter_value_and_grad(f, has_aux=True)(system)
    return v, g, sol.converged, sol.unknowns


@eqx.filter_jit
def _branch_response(system, hb, coeffs, omega, measure, dof, observable):
    """`measure` of one branch point given by its full coefficients (compiled once per system structure)."""
    return response(system, hb, hb.reduce_coeffs(system, coeffs, omega), omega, measure, dof=dof, observable=observable)


def band_peak_objective(
    omega_min: float,
    omega_max: float,
    *,
    measure: str = "rms",
    dof: int = 0,
    observable=None,
    refine: int = 4,
    branch_range: tuple[float, float] | None = None,
    restart_omega: float | None = None,
    system_map: Callable | None = None,
    **continuation_kwargs,
) -> Callable:
    """Objective: the largest `measure` over the period-1 branch in ``[omega_min, omega_max]``.

    Each call continues the branch over the band (`continuation_kwargs` go to
    [`hypoidjax.continuation`][]; e.g. `harmonics`), takes its largest response, refines the
    peak frequency by parabolic steps of fixed-Ω solves started from the best point, and
    differentiates the peak value at the refined Ω by the implicit function theorem. Where the
    maximum is a smooth extremum that fixed-Ω derivative is the derivative of the maximum
    (Danskin's theorem). Where it sits at a corner of the branch (contact loss begins there),
    the solution at that Ω is only one-sidedly differentiable and the gradient is a descent
    direction at best: [`hypoidjax.optimise_design`][]'s line search accepts a step only if
    the re-solved objective falls.
    `branch_range` is the continuation's range (default the band), for bands whose lower
    end lies where the linear start guess does not converge. If the start fails anyway (a
    design whose response at the range's lower end is already large, so Newton from the
    linear solution diverges), the branch is continued again from `restart_omega` (default
    half the lower end), where the response is nearly linear, up through the band.
    `system_map`: optional ``design -> system`` (a JAX function) applied before every solve,
    for designs whose free parameters are not leaves of the system itself (e.g. factors that
    scale a built system's matrices); the gradient is then with respect to the design's
    leaves. Default ``None``: the design is the system.
    The returned `start` is the peak solution (the next call's refinement starts there).
    """
    kw = {"stability": False, "locate": False, **continuation_kwargs}
    lo_range, hi_range = branch_range or (omega_min, omega_max)
    restart = 0.5 * lo_range if restart_omega is None else float(restart_omega)

    def objective(system: AbstractSystem, start=None) -> Evaluation:
        sc = nondifferentiable(system)
        sc = sc if system_map is None else system_map(sc)
        br = continuation(sc, lo_range, hi_range, **kw)
        if br.result == RESULTS.start_failed:
            br = continuation(sc, restart, hi_range, **kw)
        hb = br.hb
        n = int(br.n_points)
        w = np.asarray(br.omega)[:n]
        inband = (w >= omega_min) & (w <= omega_max)
        if not br.ok or not np.any(inband):
            return Evaluation(float("nan"), None, False, start, {"message": br.result_message()})
        vals = np.array(
            [
                float(_branch_response(sc, hb, br.coeffs[i], br.omega[i], measure, dof, observable))
                if inband[i]
                else -np.inf
                for i in range(n)
            ]
        )
        i = int(np.argmax(vals))
        omega = float(w[i])
        x = hb.reduce_coeffs(sc, br.coeffs[i], br.omega[i])
        h = 0.25 * max(abs(w[min(i + 1, n - 1)] - w[max(i - 1, 0)]), 1e-4)
        val, g, ok, x = _point_value_grad(system, hb, x, jnp.asarray(omega), measure, dof, observable, system_map)
        for _ in range(refine):
            trial = []
            for dw in (-h, h):
                v2, _, ok2, x2 = _point_value_grad(
                    system, hb, x, jnp.asarray(omega + dw), measure, dof, observable, system_map
                )
                trial.append((float(v2) if bool(ok2) else -np.inf, omega + dw, x2))
            (vm, wm, _), (vp, wp, _) = trial
            v0 = float(val)
            curv = vm - 2 * v0 + vp
            if np.isfinite(curv) and curv < 0:
                shift = float(np.clip(0.5 * h * (vm - vp) / curv, -h, h))
            else:
                shift = h if vp > vm else -h
            wn = float(np.clip(omega + shift, omega_min, omega_max))
            vn, gn, okn, xn = _point_value_grad(system, hb, x, jnp.asarray(wn), measure, dof, observable, system_map)
            if bool(okn) and float(vn) >= v0:
                omega, val, g, ok, x = wn, vn, gn, okn, xn
            h *= 0.3
        info = {"peak_omega": omega, "branch_points": n}
        return Evaluation(float(val), g, bool(ok), (x, omega), info)

    return objective
