"""Gradient-based design with optax against nonlinear response measures.

The free parameters are leaves of the system selected by ``where(system) -> tuple of leaves``
(as for `eqx.tree_at`). Each is bounded, ``p = lo + (hi - lo) σ(z)`` with ``z`` unconstrained
(the logistic σ), so the optimiser never leaves the box. An objective returns its value, its
gradient with respect to the system (from the implicit sensitivities of
[`hypoidjax.solve_periodic`][] and friends), whether every solve converged, and the start
data for the next call (the previous optimum's solutions), so each iteration re-uses the
last branch. A failed solve is recorded in the history and its step is undone with a halved
step size; it is never used as an objective value.
"""

from collections.abc import Callable, Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax

from .._solvers.continuation import continuation
from .._system import AbstractSystem
from .sensitivity import nondifferentiable, response, solve_periodic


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
    - `history`: one dict per iteration (``iteration, params..., objective, response, penalty,
      grad_norm, ok, step_scale``); `n_evaluations`: objective calls; `message`.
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
    optimiser: optax.GradientTransformation | None = None,
    steps: int = 30,
    penalty: Callable | None = None,
    tol: float = 1e-6,
    gtol: float = 1e-6,
    max_failures: int = 4,
    names: Sequence[str] | None = None,
) -> DesignResult:
    """Minimise ``objective(system) + penalty(params)`` over the bounded leaves `where(system)`.

    **Arguments:**

    - `objective`: ``(system, start) -> Evaluation`` (see [`hypoidjax.band_peak_objective`][]).
    - `system`: the initial design; `where`: ``system -> leaf or tuple of leaves``.
    - `lower`, `upper`: one bound per leaf (the initial values must lie strictly inside).
    - `start`: start data for the first objective call (e.g. a branch); then each call gets
      the previous converged call's `start`.
    - `optimiser`: an optax transformation (default ``optax.adam(0.2)`` in the unconstrained
      coordinates).
    - `steps`: iterations; `tol`: stop when the objective changes by less than `tol`
      (relative) over two iterations; `gtol`: stop when the gradient norm in the
      unconstrained coordinates falls below `gtol`.
    - `penalty`: optional ``params -> scalar`` cost added to the objective (a JAX function).
    - `max_failures`: consecutive failed evaluations before giving up.
    - `names`: parameter names for the history (default ``p0, p1, ...``).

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
    opt = optimiser if optimiser is not None else optax.adam(0.2)
    pen = penalty if penalty is not None else (lambda p: jnp.zeros(()))
    pen_vg = jax.jit(jax.value_and_grad(lambda p: pen(p)))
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
def _point_value_grad(system, hb, x0, omega, measure, dof, observable):
    def f(s):
        sol = solve_periodic(s, omega, hb, x0)
        return response(s, hb, sol.coeffs, sol.omega, measure, dof=dof, observable=observable), sol

    (v, sol), g = eqx.filter_value_and_grad(f, has_aux=True)(system)
    return v, g, sol.converged, sol.coeffs


def band_peak_objective(
    omega_min: float,
    omega_max: float,
    *,
    measure: str = "rms",
    dof: int = 0,
    observable=None,
    refine: int = 4,
    branch_range: tuple[float, float] | None = None,
    **continuation_kwargs,
) -> Callable:
    """Objective: the largest `measure` over the period-1 branch in ``[omega_min, omega_max]``.

    Each call continues the branch over the band (`continuation_kwargs` go to
    [`hypoidjax.continuation`][]; e.g. `harmonics`), takes its largest response, refines the
    peak frequency by parabolic steps of fixed-Ω solves started from the best point, and
    differentiates the peak value at the refined Ω by the implicit function theorem. By
    Danskin's theorem that fixed-Ω derivative is the derivative of the maximum over the
    branch, also where the maximum sits at a kink of the piecewise-smooth branch.
    `branch_range` is the continuation's range (default the band), for bands whose lower
    end lies where the linear start guess does not converge.
    The returned `start` is the peak solution (the next call's refinement starts there).
    """
    kw = {"stability": False, "locate": False, **continuation_kwargs}

    def objective(system: AbstractSystem, start=None) -> Evaluation:
        sc = nondifferentiable(system)
        br = continuation(sc, *(branch_range or (omega_min, omega_max)), **kw)
        hb = br.hb
        n = int(br.n_points)
        w = np.asarray(br.omega)[:n]
        inband = (w >= omega_min) & (w <= omega_max)
        if not br.ok or not np.any(inband):
            return Evaluation(float("nan"), None, False, start, {"message": br.result_message()})
        vals = np.array(
            [
                float(
                    response(
                        sc,
                        hb,
                        hb.reduce_coeffs(sc, br.coeffs[i], br.omega[i]),
                        br.omega[i],
                        measure,
                        dof=dof,
                        observable=observable,
                    )
                )
                if inband[i]
                else -np.inf
                for i in range(n)
            ]
        )
        i = int(np.argmax(vals))
        omega = float(w[i])
        x = hb.reduce_coeffs(sc, br.coeffs[i], br.omega[i])
        h = 0.25 * max(abs(w[min(i + 1, n - 1)] - w[max(i - 1, 0)]), 1e-4)
        val, g, ok, x = _point_value_grad(system, hb, x, jnp.asarray(omega), measure, dof, observable)
        for _ in range(refine):
            trial = []
            for dw in (-h, h):
                v2, _, ok2, x2 = _point_value_grad(system, hb, x, jnp.asarray(omega + dw), measure, dof, observable)
                trial.append((float(v2) if bool(ok2) else -np.inf, omega + dw, x2))
            (vm, wm, _), (vp, wp, _) = trial
            v0 = float(val)
            curv = vm - 2 * v0 + vp
            if np.isfinite(curv) and curv < 0:
                shift = float(np.clip(0.5 * h * (vm - vp) / curv, -h, h))
            else:
                shift = h if vp > vm else -h
            wn = float(np.clip(omega + shift, omega_min, omega_max))
            vn, gn, okn, xn = _point_value_grad(system, hb, x, jnp.asarray(wn), measure, dof, observable)
            if bool(okn) and float(vn) >= v0:
                omega, val, g, ok, x = wn, vn, gn, okn, xn
            h *= 0.3
        info = {"peak_omega": omega, "branch_points": n}
        return Evaluation(float(val), g, bool(ok), (x, omega), info)

    return objective
