"""Pseudo-arclength continuation of harmonic-balance solutions in Ω (section 3.3.2).

The unknowns ``u = (x, Ω)`` (the discretisation's coefficients and the frequency) follow the
solution curve ``R(x, Ω) = 0``. Each step predicts along the unit tangent ``τ`` (the null
vector of ``[∂R/∂x, ∂R/∂Ω]``, oriented by ``τ_prev · τ > 0``), ``u_pred = u + h τ``, and
corrects with a bordered Newton on ``R(u) = 0, τ · (u - u_pred) = 0``.

Step control keeps the curve resolved: the arclength ``h`` adapts to the Newton iteration
count, to the turn of the tangent per step (target `turn_deg`, steps turning more than
`max_turn_deg` are retried smaller) and to the relative change of the solution
``‖Δx‖ / ‖x‖`` (target `max_rel_change`, three times that is retried smaller); the Ω-advance of
a step is at most `max_step_omega`. A step whose predictor would leave ``[omega_min,
omega_max]`` is replaced by a final one solved with the border ``e_Ω``, so the branch ends
exactly at the bound. Below `min_step` the branch ends with a result code, keeping every
converged point. Every accepted point gets its Floquet multipliers. The whole loop and its
statistics are one compiled ``lax.while_loop`` over fixed-size buffers. The multipliers are
computed after it by a second program, which holds the only copy of the Floquet propagator;
bifurcations are then located between neighbouring points by a third (the search of
[`hypoidjax.locate_bifurcation`][], run in rounds that take their multipliers from the second).
"""

import concurrent.futures
import dataclasses
import inspect
import itertools
import operator
import time

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Complex, Float, Int

from .._cache import compiled_program
from .._fourier import basis
from .._host import device_array
from .._results import RESULTS
from .._system import AbstractSystem
from .._validation import check_dof, check_int
from .bifurcation import (
    KINDS,
    LOCATE_BATCH,
    PEAK,
    BifurcationPoint,
    BracketEnds,
    _blank_rounds,
    _locate_round,
    _masked_multipliers,
    bordered_newton,
    branch_tests,
    locate_options,
    n_multipliers,
    point_fields,
    unknown_ends,
)
from .floquet import _in_chunks, branch_multipliers, default_floquet_steps
from .hbm import HarmonicBalance, check_excitation_periodic, signal_statistics, solve_hbm


FORMULATIONS = ("auto", "full", "condensed")

#: Bifurcation labels stored per point (a located point between point i-1 and i labels i).
BIFURCATION_LABELS = ("", "fold", "period-doubling", "neimark-sacker")
NO_BIFURCATION, FOLD, PERIOD_DOUBLING, NEIMARK_SACKER = range(4)
_STABILITY_KINDS = ("fold", "period-doubling", "neimark-sacker")


@dataclasses.dataclass(frozen=True)
class BranchSegment:
    """A piece of a branch of one stability, for plotting.

    `omega`, `mean`, `rms`, `xmax`, `xmin`: NumPy arrays in branch order, including the
    located points that bound the piece (`start`, `stop`: [`hypoidjax.BifurcationPoint`][] or
    ``None`` at the branch ends), so consecutive segments meet exactly there. `stable`: the
    stability of the piece; `kind`: ``""`` if stable, otherwise how its leading multiplier left
    the unit circle (``"fold"``: real > 1, ``"period-doubling"``: real < -1,
    ``"neimark-sacker"``: complex).
    """

    stable: bool
    kind: str
    omega: np.ndarray
    mean: np.ndarray
    rms: np.ndarray
    xmax: np.ndarray
    xmin: np.ndarray
    start: BifurcationPoint | None
    stop: BifurcationPoint | None


def _check_kind(where: str, kind) -> None:
    """Refuse a bifurcation `kind` that no located point or unstable piece can have."""
    if kind is not None and kind not in _STABILITY_KINDS:
        raise ValueError(f"`{where}(kind=...)` got {kind!r}; expected None or one of {list(_STABILITY_KINDS)}.")


def _instability_kind(mu) -> str:
    lead = complex(mu[0])
    if abs(lead.imag) > 1e-6 * abs(lead):
        return "neimark-sacker"
    return "period-doubling" if lead.real < 0 else "fold"


class Branch(eqx.Module):
    """A continued branch of periodic solutions; rows ``i < n_points`` are valid, in order.

    Per point: `omega` (Ω), `coeffs` ``(2R+1, ndof)`` (all DOFs, whatever the discretisation's
    unknowns), `unknowns` (the flattened Newton unknowns ``x`` of `hb`, for restarts), `mean`,
    `rms` (of the output DOF minus its mean), `xmax`, `xmin`, `multipliers` (Floquet, largest
    modulus first, rigid modes removed), `stable`, `label` (index into `BIFURCATION_LABELS`: a
    located point between this point and the previous one), `iterations` (Newton), `converged`,
    `valid`, and `domega_ds` (tangent's Ω component). `result` says how the branch ended.
    `located`: the located bifurcations ([`hypoidjax.BifurcationPoint`][]) in branch order;
    `peak_point`: the located maximum of the RMS. `stability`: whether Floquet multipliers
    were computed (`floquet_unresolved` lists the points where they could not be).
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
    located: tuple = ()
    peak_point: BifurcationPoint | None = None
    stability: bool = eqx.field(static=True, default=True)

    @property
    def converged(self) -> Bool[Array, " P"]:
        """Per point: converged. Only converged points are ever stored, so this is `valid`."""
        return self.valid

    def __len__(self) -> int:
        return int(self.n_points)

    @property
    def ok(self) -> bool:
        """Whether the branch ended successfully (it reached the end of the frequency range)."""
        return bool(np.asarray(self.result._value) == RESULTS.successful._value)

    def floquet_unresolved(self) -> np.ndarray:
        """Indices of the points whose Floquet multipliers are NaN although stability was
        asked for: their period had more switch crossings than the propagator resolves
        (`floquet_steps` on the exact piecewise-constant path, ``max(8, floquet_steps / 2)`` on
        the others; a period-n impact orbit can have more). Their `stable` is
        False by default, not by analysis; rerun with more `floquet_steps`."""
        if not self.stability:
            return np.zeros(0, int)
        mu = np.asarray(self.multipliers)[: int(self.n_points)]
        return np.flatnonzero(~np.all(np.isfinite(mu), axis=1))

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

    def bifurcations(self, kind: str | None = None) -> list[BifurcationPoint]:
        """The located bifurcations in branch order, each once (optionally only one `kind`).

        Each is a [`hypoidjax.BifurcationPoint`][] (Ω, coefficients, multipliers, RMS,
        amplitude; `to_dict()` for JSON); it also unpacks as ``(index, kind, Ω)``. `kind`:
        ``"fold"``, ``"period-doubling"`` or ``"neimark-sacker"`` (the peak is `peak()`).
        """
        _check_kind("Branch.bifurcations", kind)
        return [p for p in self.located if kind is None or p.kind == kind]

    def turning_points(self, merge_tol: float = 0.0) -> list[float]:
        """Ω of the located folds, in branch order (the folds of `bifurcations()`).

        ``merge_tol > 0`` cancels consecutive folds closer than that in Ω in pairs (a
        microscopic 'Z' that truncation error can put at the sharp corners impacts make).
        """
        folds: list[float] = []
        for p in self.bifurcations("fold"):
            w = float(p.omega)
            if merge_tol > 0 and folds and abs(w - folds[-1]) < merge_tol:
                folds.pop()
            else:
                folds.append(w)
        return folds

    def peak(self) -> BifurcationPoint:
        """The located maximum of the RMS along the branch (kind ``"peak"``).

        Located as a zero of the RMS slope along the curve on either side of the largest grid
        point, keeping the largest of those and the grid point (along an AFT branch the RMS is
        only piecewise smooth); the grid point itself when the maximum is at a branch end.
        """
        if self.peak_point is None:
            raise ValueError("`Branch.peak()`: the branch has no points.")
        return self.peak_point

    def segments(self) -> list[BranchSegment]:
        """Pieces of one stability, split at the located stability changes.

        Where the stability changes between two points, the pieces end exactly at the nearest
        located fold / period-doubling / Neimark-Sacker point between the neighbouring changes
        (the Floquet multiplier of a truncated solution reaches +1 a little off the
        harmonic-balance turning point), which both pieces share;
        where no located point explains a change (a multiplier touching the unit circle within
        `stable_tol`), the pieces share the first point of the new stability.
        """
        d = self.to_numpy()
        n = len(d["omega"])
        if n == 0:
            return []
        keys = ("omega", "mean", "rms", "xmax", "xmin")
        at = {p.index: p for p in self.located if p.kind in _STABILITY_KINDS}
        changes = [c for c in range(1, n) if d["stable"][c] != d["stable"][c - 1]]
        cuts: dict[int, BifurcationPoint | None] = {}
        for j, c in enumerate(changes):
            # The nearest located point between the neighbouring changes explains this one.
            lo = max(changes[j - 1] if j else 1, max(cuts, default=0) + 1)
            hi = changes[j + 1] if j + 1 < len(changes) else n - 1
            near = sorted((i for i in at if lo <= i <= hi and i not in cuts), key=lambda i: abs(i - c))
            cuts[near[0] if near else c] = at[near[0]] if near else None
        pieces, start, start_pt = [], 0, None
        for c in sorted(cuts) + [n]:
            stop_pt = cuts.get(c)
            rows = {k: list(d[k][start:c]) for k in keys}
            if start_pt is not None:
                for k in keys:
                    rows[k].insert(0, float(getattr(start_pt, k)))
            if c < n:
                for k in keys:
                    rows[k].append(float(getattr(stop_pt, k)) if stop_pt is not None else float(d[k][c]))
            inner = d["stable"][start:c] if c > start else d["stable"][start : start + 1]
            seg_stable = bool(np.mean(inner) >= 0.5)
            kind = "" if seg_stable else _instability_kind(d["multipliers"][min(start + (c - start) // 2, n - 1)])
            pieces.append(BranchSegment(seg_stable, kind, *(np.asarray(rows[k]) for k in keys), start_pt, stop_pt))
            start, start_pt = c, stop_pt
        return pieces

    def stable_ranges(self) -> list[tuple[float, float]]:
        """Ω intervals ``(lo, hi)`` of the stable pieces (ends at located points)."""
        return [(float(s.omega.min()), float(s.omega.max())) for s in self.segments() if s.stable]

    def unstable_ranges(self, kind: str | None = None) -> list[tuple[float, float]]:
        """Ω intervals ``(lo, hi)`` of the unstable pieces, optionally of one instability `kind`
        (``"fold"`` for the saddles between folds, ``"period-doubling"``, ``"neimark-sacker"``)."""
        _check_kind("Branch.unstable_ranges", kind)
        return [
            (float(s.omega.min()), float(s.omega.max()))
            for s in self.segments()
            if not s.stable and (kind is None or s.kind == kind)
        ]

    def time_series(self, i: int, n_time: int = 512, n_periods: int = 1):
        """``(t, q)`` of point `i` over `n_periods` response periods ``2πν/Ω``: `n_time` samples
        per period, ``q`` ``(n_time n_periods, ndof)``. `i` counts from the end when negative,
        as for a sequence (``-1`` is the last point)."""
        n = len(self)
        try:
            k = None if isinstance(i, bool) else operator.index(i)
        except TypeError:
            k = None
        if k is None or not -n <= k < n:
            expected = f"an integer point index, {-n} <= i < {n}"
            raise IndexError(f"`Branch.time_series(i=...)` got {i!r}; expected {expected}.")
        i = k % n
        check_int("Branch.time_series", "n_time", n_time, 1)
        check_int("Branch.time_series", "n_periods", n_periods, 1)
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
    max_step_omega: Array
    tol: Array
    stable_tol: Array
    cos_max_turn: Array
    turn: Array
    max_rel_change: Array


def _step_factor(iters, cos_turn, rel_change, opts: _Options):
    """Step multiplier from the Newton count, the tangent's turn and the solution's change."""
    by_newton = jnp.where(iters <= 3, 1.6, jnp.where(iters >= 7, 0.6, 1.0))
    angle = jnp.arccos(jnp.clip(cos_turn, -1.0, 1.0))
    by_turn = jnp.clip(opts.turn / jnp.maximum(angle, 1e-12), 0.5, 2.0)
    by_change = jnp.clip(opts.max_rel_change / jnp.maximum(rel_change, 1e-300), 0.5, 2.0)
    return jnp.minimum(by_newton, jnp.minimum(by_turn, by_change))


@eqx.filter_jit
def _continue(system, hb, omega_min, omega_max, omega_start, x0, direction, opts: _Options):
    """The compiled loop and the per-point statistics. Point 0 is solved by the same bordered
    Newton with the border ``±e_Ω`` (which pins Ω = `omega_start`), and so is the final point at
    the bound, so one traced corrector serves every point.

    The branch has no multipliers yet (NaN, and no point stable): `_run` computes them with
    `_masked_multipliers`, the program its locator also takes them from (one copy of the
    Floquet propagator for both: ch3 R = 16, a cold compile of the three programs 4.8-6.6 s
    against 8.1-8.8 s for the loop and the locator with a copy each), or, under a
    transformation (a vmap over systems), with `_branch_multipliers` in the same trace.

    **Returns:** ``(branch, frozen)``: the branch and `system.frozen()`, which the locator takes
    instead of the system (freezing the rotor's structure, a spectrum included, cost about
    2 ms of each locator call, as much as its iterations)."""
    system = system.frozen()
    shape = x0.shape
    nu = x0.size + 1
    p = opts.max_points
    if opts.damped_start:
        x0 = hb.reduce_coeffs(system, solve_hbm(system, omega_start, hb, x0, atol=0.1 * opts.tol).coeffs, omega_start)
    u_start = jnp.concatenate([x0.ravel(), omega_start[None]])
    n_mu = n_multipliers(system)

    bufs = dict(u=jnp.zeros((p, nu)), it=jnp.zeros(p, int), ds=jnp.zeros(p))
    e_omega = jnp.zeros(nu).at[-1].set(1.0)
    state = dict(
        i=jnp.asarray(0),
        u=u_start,
        tau=direction * e_omega,
        h=jnp.zeros(()),
        force_final=jnp.asarray(False),
        done=jnp.asarray(False),
        result=RESULTS.successful,
        bufs=bufs,
    )

    def body(st):
        i, u, tau, h = st["i"], st["u"], st["tau"], st["h"]
        first = i == 0
        # Predictor, 0.95 `max_step_omega` in Ω at most (a corrected step beyond `max_step_omega`
        # is retried smaller); a step leaving the range becomes the final
        # step onto the bound, solved with the border e_Ω.
        tw = tau[-1]
        h_use = jnp.minimum(h, 0.95 * opts.max_step_omega / jnp.maximum(jnp.abs(tw), 1e-300))
        w_pred = u[-1] + h_use * tw
        final = ~first & (st["force_final"] | (w_pred > omega_max) | (w_pred < omega_min))
        bound = jnp.where(tw > 0, omega_max, omega_min)
        h_use = jnp.where(final, (bound - u[-1]) / jnp.where(tw == 0, 1.0, tw), h_use)
        u_pred = u + h_use * tau
        border = jnp.where(final, e_omega, tau)
        max_newton = jnp.where(first, jnp.maximum(30, opts.newton_steps), opts.newton_steps)
        u_new, iters, converged, t_new = bordered_newton(system, hb, shape, u_pred, border, opts.tol, max_newton)
        # Oriented along the previous tangent (the final step's border is e_Ω, not τ).
        tau_new = jnp.where(jnp.dot(t_new, tau) < 0, -t_new, t_new)
        cos_turn = jnp.dot(tau_new, tau)
        dx = jnp.linalg.norm(u_new[:-1] - u[:-1])
        rel_change = dx / jnp.maximum(jnp.maximum(jnp.linalg.norm(u[:-1]), jnp.linalg.norm(u_new[:-1])), 1e-12)
        tiny = h_use <= 2 * opts.min_step
        small_omega = jnp.abs(u_new[-1] - u[-1]) <= opts.max_step_omega
        resolved = (cos_turn > opts.cos_max_turn) & (((rel_change <= 3 * opts.max_rel_change) & small_omega) | tiny)
        ok = converged & (first | resolved)
        w_new = u_new[-1]
        outside = ~first & ~final & ((w_new > omega_max) | (w_new < omega_min))

        small = {k: v for k, v in st.items() if k != "bufs"}

        def accept(_):
            h_new = jnp.where(
                first,
                opts.step,
                jnp.clip(h_use * _step_factor(iters, cos_turn, rel_change, opts), opts.min_step, opts.max_step),
            )
            full = i + 1 >= p
            done = final | full
            res = RESULTS.where(full & ~final, RESULTS.max_branch_points, RESULTS.successful)
            return dict(
                i=i + 1,
                u=u_new,
                tau=tau_new,
                h=h_new,
                force_final=jnp.asarray(False),
                done=done,
                result=res,
            )

        def overshoot(_):
            # The corrector crossed the bound: redo this step as the final one.
            return small | dict(force_final=jnp.asarray(True))

        def reject(_):
            h_new = 0.5 * h_use
            done = first | (h_new < opts.min_step)
            res = RESULTS.where(
                first,
                RESULTS.start_failed,
                RESULTS.where(done, RESULTS.continuation_step_too_small, RESULTS.successful),
            )
            return small | dict(h=h_new, force_final=jnp.asarray(False), done=done, result=res)

        branch_index = jnp.where(ok, jnp.where(outside, 1, 0), 2)
        # The buffers are written outside the conditional (row p, past the end, is dropped):
        # passed through its branches they were copied on every step (2 x 0.5 MB at 2000 points).
        row = jnp.where(branch_index == 0, i, p)
        b = st["bufs"]
        bufs = dict(
            u=b["u"].at[row].set(u_new, mode="drop"),
            it=b["it"].at[row].set(iters, mode="drop"),
            ds=b["ds"].at[row].set(tau_new[-1], mode="drop"),
        )
        return jax.lax.switch(branch_index, (accept, overshoot, reject), None) | dict(bufs=bufs)

    st = jax.lax.while_loop(lambda st: ~st["done"], body, state)
    u = st["bufs"]["u"]
    coeffs = _valid_rows(lambda r: hb.full_coeffs(system, r[:-1].reshape(shape), r[-1]), u, st["i"])
    bufs = st["bufs"] | dict(coeffs=coeffs, mu=jnp.full((p, n_mu), jnp.nan + 0j))
    return _statistics(hb, st["i"], bufs, st["result"], opts), system


#: Rows per vmapped chunk of `_valid_rows`.
_ROW_CHUNK = 64


def _valid_rows(fn, rows, n):
    """``vmap(fn)`` over the first `n` of `rows` ``(P, ...)``, zero past them, `_ROW_CHUNK`
    rows at a time (`_in_chunks`), so a branch of 534 points in a 2000-point buffer pays for
    576 rows, not 2000 (the rotor's coefficients: 37 ms over the whole buffer)."""
    p = rows.shape[0]
    out = jax.tree.map(lambda s: jnp.zeros((p, *s.shape), s.dtype), jax.eval_shape(fn, rows[0]))

    def update(out, idx):
        vals = jax.vmap(fn)(rows[jnp.minimum(idx, p - 1)])
        keep = jnp.where(idx < n, idx, p)  # past the branch (or the buffer): dropped
        return jax.tree.map(lambda o, v: o.at[keep].set(v, mode="drop"), out, vals)

    return _in_chunks(n, p, update, out, _ROW_CHUNK)


def _branch_multipliers(system, hb, coeffs, omega, n, opts: _Options):
    """Floquet multipliers ``(P, m)`` of the first `n` accepted points, in a trace (a vmap over
    systems): `branch_multipliers` after the continuation loop, in loops of their own (the
    same monodromy ran about 1.8x slower inside the loop's accept branch, an XLA conditional,
    than at the top level of a loop body, and nothing in the step control needs it)."""
    return branch_multipliers(system, hb, lambda k: coeffs[k], omega, n, opts.floquet_steps)


def _host_multipliers(system, branch: "Branch", opts: _Options, fn=None):
    """The branch's multipliers ``(P, m)`` (NumPy; NaN past its points) by `_masked_multipliers`
    (or `fn`, its compiled program), `LOCATE_BATCH` points a call: on a rotor with a
    constant-stiffness mesh the points of a call that stay in contact share one
    eigendecomposition (`branch_multipliers`)."""
    fn = _masked_multipliers if fn is None else fn
    n, hb = int(branch.n_points), branch.hb
    coeffs, omega = np.asarray(branch.coeffs), np.asarray(branch.omega)
    mu = np.full((coeffs.shape[0], n_multipliers(system)), np.nan + 0j)
    calls = []
    for c in range(0, n, LOCATE_BATCH):  # every call dispatched before the first result is read
        m = min(LOCATE_BATCH, n - c)
        cc, oo = np.zeros((LOCATE_BATCH, *coeffs.shape[1:])), np.ones(LOCATE_BATCH)
        cc[:m], oo[:m] = coeffs[c : c + m], omega[c : c + m]
        calls.append((c, m, fn(system, hb, cc, oo, np.arange(LOCATE_BATCH) < m, opts.floquet_steps)))
    for c, m, out in calls:
        mu[c : c + m] = np.asarray(out)[:m]
    return mu


def _with_multipliers(branch: "Branch", mu, opts: _Options) -> "Branch":
    """`branch` with the multipliers `mu` ``(P, m)`` (NumPy from `_host_multipliers`, or traced)
    and the stability they give."""
    if isinstance(mu, np.ndarray):
        stable = (np.abs(mu[:, 0]) <= 1 + float(opts.stable_tol)) & np.asarray(branch.valid)
        mu, stable = device_array(mu, complex), device_array(stable, bool)
    else:
        stable = (jnp.abs(mu[:, 0]) <= 1 + opts.stable_tol) & branch.valid
    return eqx.tree_at(lambda b: (b.multipliers, b.stable), branch, (mu, stable))


def _statistics(hb, n, bufs, result, opts: _Options) -> Branch:
    p = opts.max_points
    valid = jnp.arange(p) < n
    u, coeffs = bufs["u"], bufs["coeffs"]
    stats = _valid_rows(lambda c: jnp.stack(signal_statistics(hb, c, opts.dof)), coeffs, n).T
    mu = bufs["mu"]
    stable = jnp.zeros(p, bool)  # `_with_multipliers` sets it (with stability)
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
        label=jnp.zeros(p, int),
        iterations=bufs["it"],
        valid=valid,
        domega_ds=bufs["ds"],
        n_points=n,
        result=result,
        hb=hb,
        dof=opts.dof,
        stability=bool(opts.stability),
    )


def _point_record(hb, kind, index, u, mu, g, ok, coeffs, dof) -> BifurcationPoint:
    """The record of branch point ``u = [x, Ω]`` whose DOFs' coefficients are `coeffs`, in NumPy
    arrays like the located points'."""
    u, coeffs = np.asarray(u), np.asarray(coeffs)
    host = point_fields(hb, u, np.asarray(mu), np.asarray(g, float), np.asarray(bool(ok)), coeffs, dof, xp=np)
    return BifurcationPoint(kind=kind, index=int(index), **{f: np.asarray(x) for f, x in host.items()})


#: Sign changes of the Neimark-Sacker test smaller than this on both sides are rounding noise
#: (e.g. an undamped pair that stays on the unit circle).
_NS_NOISE = 1e-8


def _brackets(branch: Branch, stability: bool, tests=None) -> list[tuple[int, str]]:
    """``(i, kind)`` for every sign change of a test function between points i-1 and i
    (`tests`: the branch's `branch_tests`, if the caller has them)."""
    n = int(branch.n_points)
    if n < 2:
        return []
    if tests is None:
        tests = branch_tests(np.asarray(branch.multipliers)[:n], np.asarray(branch.domega_ds)[:n])
    sign = np.sign(tests)
    out = []
    for i in range(1, n):
        if sign[i, 0] != sign[i - 1, 0]:
            out.append((i, "fold"))
        if not stability:
            continue
        if np.isfinite(tests[i - 1 : i + 1, 1]).all() and sign[i, 1] != sign[i - 1, 1]:
            out.append((i, "period-doubling"))
        ns = tests[i - 1 : i + 1, 2]
        if np.isfinite(ns).all() and sign[i, 2] != sign[i - 1, 2] and np.abs(ns).min() > _NS_NOISE:
            out.append((i, "neimark-sacker"))
    return out


def _is_neimark_sacker(mu) -> bool:
    mu = np.asarray(mu)
    pair = (np.abs(mu.imag) > 1e-6 * np.abs(mu)) & (np.abs(np.abs(mu) - 1) < 1e-4)
    return bool(pair.any())


def _close(p: BifurcationPoint, q: BifurcationPoint, merge: float, state: float = 0.1) -> bool:
    """Whether two folds are closer than `merge` in Ω and `state` (10 %) in the state."""
    dc = np.linalg.norm(np.asarray(p.coeffs) - np.asarray(q.coeffs))
    return abs(float(p.omega) - float(q.omega)) < merge and dc < state * (1 + np.linalg.norm(np.asarray(q.coeffs)))


def _fold_clusters(folds: list, merge: float, state: float = 0.1) -> list[list]:
    """Runs of consecutive folds, each closer than `merge` in Ω and `state` in the state to the last."""
    clusters = []
    for p in folds:
        if clusters and _close(p, clusters[-1][-1], merge, state):
            clusters[-1].append(p)
        else:
            clusters.append([p])
    return clusters


def _extreme(cluster: list, domega_ds):
    """The fold an odd cluster stands for: its largest Ω for a turn from increasing to
    decreasing Ω, its smallest for the opposite turn."""
    right = domega_ds[cluster[0].index - 1] > 0
    return (max if right else min)(cluster, key=lambda q: float(q.omega))


def _merge_folds(located: list, domega_ds, merge: float) -> list:
    """One fold per cluster of consecutive folds closer than `merge` in Ω and 10 % in the state.

    At the sharp corners that impacts make, the piecewise-smooth AFT curve can turn back and
    forth on a scale far below the physics (a microscopic 'Z'). A cluster with an odd number
    of folds is one turning point, reported at its extreme Ω (the largest for a turn from
    increasing to decreasing Ω); an even cluster is a wiggle, not a fold, and is dropped.
    """
    folds = [p for p in located if p.kind == "fold"]
    kept = {id(_extreme(c, domega_ds)) for c in _fold_clusters(folds, merge) if len(c) % 2 == 1}
    return [p for p in located if p.kind != "fold" or id(p) in kept]


def _merge_is_decided(folds: list, domega_ds, merge: float, slack: float) -> bool:
    """Whether `_merge_folds` keeps the same folds for any Ω within `slack` of the given ones.

    The clusters must be the same with the Ω-threshold `2 slack` larger or smaller and the state
    threshold 10 % looser or stricter, and each odd cluster's extreme must lead its next most
    extreme member by more than `2 slack`.
    """
    index = lambda clusters: [[p.index for p in c] for c in clusters]
    tight = _fold_clusters(folds, merge - 2 * slack, 0.09)
    if index(tight) != index(_fold_clusters(folds, merge + 2 * slack, 0.11)):
        return False
    for c in tight:
        if len(c) % 2 == 1 and len(c) > 1:
            best = _extreme(c, domega_ds)
            if min(abs(float(q.omega) - float(best.omega)) for q in c if q is not best) <= 2 * slack:
                return False
    return True


def _fold_neighbours(brackets: list, omega, merge: float) -> set[int]:
    """Fold brackets within ``2 merge`` in Ω of the next or the previous fold bracket: only
    these can join a cluster (a located fold lies beyond its bracket's Ω-range by its sagitta,
    far below `merge` at the continuation's step sizes)."""
    idx = [i for i, kind in brackets if kind == "fold"]
    near = set()
    for i, j in zip(idx, idx[1:]):
        lo_i, hi_i = sorted((omega[i - 1], omega[i]))
        lo_j, hi_j = sorted((omega[j - 1], omega[j]))
        if max(lo_j - hi_i, lo_i - hi_j) < 2 * merge:
            near |= {i, j}
    return near


#: Folds that may join a cluster are first located to this in Ω (the merge decisions need far
#: less than `omega_tol`); those the merge keeps are then located again to `omega_tol`.
_COARSE_OMEGA_TOL = 1e-6

#: Passes of a search at most (the locator's `max_iterations`, two ends and a last pass).
_LOCATE_ROUNDS = 64


def _locate_opts(hb, opts: _Options, omega_tol, multipliers=True):
    """The options of `LOCATE_BATCH` brackets (`omega_tol`, `multipliers`: per bracket or one for all)."""
    tol = float(np.asarray(opts.tol))
    return locate_options(
        hb, tol, omega_tol, opts.stability, opts.floquet_steps, opts.dof, opts.newton_steps,
        multipliers=multipliers, batch=LOCATE_BATCH,
    )  # fmt: skip


def _locate_all(
    system, branch: Branch, opts: _Options, omega_tol: float, fold_merge: float, locate_fn=None, multipliers_fn=None
) -> Branch:
    """Locate every bracketed bifurcation and the RMS peak; label the points after them.

    `locate_fn`, `multipliers_fn`: the compiled `_locate_round` and `_masked_multipliers`
    (default: those functions)."""
    hb = branch.hb
    n = int(branch.n_points)
    if n == 0:
        return branch
    unknowns = np.asarray(branch.unknowns)[:n]
    omega = np.asarray(branch.omega)[:n]
    u = np.concatenate([unknowns, omega[:, None]], axis=1)
    coarse_tol = max(omega_tol, _COARSE_OMEGA_TOL)
    fn = _locate_round if locate_fn is None else locate_fn
    mfn = _masked_multipliers if multipliers_fn is None else multipliers_fn
    n_mu = n_multipliers(system)
    mu = np.asarray(branch.multipliers)[:n]
    domega_ds = np.asarray(branch.domega_ds)[:n]
    tests = branch_tests(mu, domega_ds)  # the brackets' signs and their ends' test values

    def locate(requests) -> list[BifurcationPoint]:
        """The points located between branch points ``a`` and ``b`` (recorded at ``b``) for
        each request ``(a, b, kind, coarse)``, `LOCATE_BATCH` to a compiled call. The ends of a
        fold, period-doubling or Neimark-Sacker bracket are the branch's points, whose test
        values and multipliers the branch holds; a peak's RMS slope is evaluated at its ends.
        A coarse fold only decides a merge (the folds kept are located again): located to
        `coarse_tol`, without multipliers. Each call runs in rounds (`_locate_round`): the
        multipliers its searches wait for are computed between them (`_masked_multipliers`)."""
        out = []
        for c in range(0, len(requests), LOCATE_BATCH):
            chunk = requests[c : c + LOCATE_BATCH]
            pad = LOCATE_BATCH - len(chunk)
            a, b = (np.array([r[j] for r in chunk] + [0] * pad) for j in (0, 1))
            k = np.array([KINDS.index(r[2]) for r in chunk] + [KINDS.index("fold")] * pad)
            coarse = np.array([r[3] for r in chunk] + [False] * pad)
            real = np.arange(LOCATE_BATCH) < len(chunk)
            # Padding: known ends at one point (a = b = 0), which the rounds skip.
            known = (k != PEAK) & real
            ab = np.stack([a, b], 1)
            g = np.where(known[:, None], tests[ab, np.minimum(k, PEAK - 1)[:, None]], 0.0)
            ends = BracketEnds(g, mu[ab], known | ~real)
            batch = _locate_opts(hb, opts, np.where(coarse, coarse_tol, omega_tol), ~coarse & real)
            bracket = (u[a], u[b], k, batch, ends)
            carry, mu_in = _blank_rounds(LOCATE_BATCH, u.shape[1], n_mu), np.full((LOCATE_BATCH, n_mu), np.nan + 0j)
            records = [None] * LOCATE_BATCH
            for rounds in itertools.count():
                fields, _, carry, status, w_coeffs, w_omega = fn(
                    system, hb, *bracket, carry, mu_in, np.asarray(rounds == 0)
                )
                status = np.asarray(status)  # the round's one transfer: 1 waits, 2 finished
                done = np.flatnonzero(status == 2)
                if done.size:
                    host = {name: np.asarray(x) for name, x in fields.items()}
                    for j in done:
                        records[j] = {f: x[j, ...] for f, x in host.items()}
                waiting = status == 1
                if not waiting.any():
                    break
                if rounds > 2 * _LOCATE_ROUNDS:  # each search waits once per pass at most
                    raise RuntimeError(f"the bifurcation locator did not finish in {rounds} rounds")
                mu_in = mfn(system, hb, w_coeffs, w_omega, waiting, opts.floquet_steps)
            out += [BifurcationPoint(kind=r[2], index=r[1], **records[j]) for j, r in enumerate(chunk)]
        return out

    brackets = _brackets(branch, opts.stability, tests)
    # Folds that may merge (the back-and-forth at impact corners: 22 of the light rotor's 26
    # fold brackets, 10-30 iterations each) are located coarsely first; the merge is decided on
    # them when no fold within the coarse tolerance could change it, and only the folds it keeps
    # are located to `omega_tol`. Otherwise every fold is located to `omega_tol`, as before.
    rough = _fold_neighbours(brackets, omega, fold_merge) if fold_merge > 0 and coarse_tol > omega_tol else set()
    rms = np.asarray(branch.rms)[:n]
    k = int(np.argmax(rms))
    # The RMS is only piecewise smooth along an AFT branch (samples crossing a kink of the
    # force), so the slope can change sign more than once between two points: the peak is the
    # largest of the grid maximum and the located maxima on both sides of it.
    sides = [(a, b, "peak", False) for a, b in ((k - 1, k), (k, k + 1)) if 0 <= a and b < n]
    # Two calls at most where the brackets fit one: the first locates them (and the peak's
    # sides where they fit too), the second the coarse folds again and the peak's sides.
    early, late = (sides, []) if len(brackets) + len(sides) <= LOCATE_BATCH else ([], sides)
    first = locate([(i - 1, i, kind, i in rough and kind == "fold") for i, kind in brackets] + early)
    candidates = first[len(brackets) :]
    located = [pt for pt in first[: len(brackets)] if pt.kind != "neimark-sacker" or _is_neimark_sacker(pt.multipliers)]

    def refine(points):  # the coarse folds among `points` located again to omega_tol (and `late`)
        again = [j for j, p in enumerate(points) if p.kind == "fold" and p.index in rough]
        fine = locate([(points[j].index - 1, points[j].index, "fold", False) for j in again] + late)
        points = list(points)
        for j, p in zip(again, fine):
            points[j] = p
        return points, fine[len(again) :]

    folds = [p for p in located if p.kind == "fold"]
    coarse = [p for p in folds if p.index in rough]
    decided = all(bool(p.converged) for p in coarse) and _merge_is_decided(folds, domega_ds, fold_merge, coarse_tol)
    if coarse and decided:
        located, peaks = refine(_merge_folds(located, domega_ds, fold_merge))
    else:
        located, peaks = refine(located)
        located = _merge_folds(located, domega_ds, fold_merge)
    candidates += peaks
    label = np.zeros(opts.max_points, int)
    for pt in located:
        label[pt.index] = BIFURCATION_LABELS.index(pt.kind)
    mu_k = np.asarray(branch.multipliers)[k]
    peak = _point_record(hb, "peak", k, u[k], mu_k, np.nan, True, np.asarray(branch.coeffs)[k], opts.dof)
    for cand in candidates:
        if bool(cand.converged) and float(cand.rms) > float(peak.rms):
            peak = cand
    return eqx.tree_at(
        lambda b: (b.label, b.located, b.peak_point),
        branch,
        (device_array(label, int), tuple(located), peak),
        is_leaf=lambda x: x is None,
    )


def _discretisation(system, hb, formulation, harmonics, samples, subharmonic):
    """The discretisation object `continuation` works with (see its `hb`, `formulation`)."""
    if formulation not in FORMULATIONS:
        raise ValueError(f"`continuation(formulation={formulation!r})`: expected one of {FORMULATIONS}.")
    check_excitation_periodic("continuation", system)
    if hb is not None:
        return hb
    if formulation == "auto":
        formulation = "condensed" if system.has_structure() else "full"
    if formulation == "condensed":
        try:
            from .condensed import CondensedHarmonicBalance
        except ImportError as err:
            raise ValueError(
                '`continuation(formulation="condensed")`: the condensed harmonic balance is not available '
                f'({err}); use formulation="full".'
            ) from None
        return CondensedHarmonicBalance(harmonics, samples, subharmonic)
    return HarmonicBalance(harmonics, samples, subharmonic)


@eqx.filter_jit
def _initial_unknowns(hb, system):
    """`hb.initial_coeffs(system)` as one compiled call (through the program store).

    Evaluated eagerly, its dozen small operations each compile on their own in a new process
    (0.5 s of a repeated `hypoidjax frf ch3-baseline` run, measured with py-spy); one program is
    one compile, and a stored one is not even traced (the rotor's static equilibrium: 0.85 s).
    """
    return jnp.asarray(hb.initial_coeffs(system), float)


def _start_unknowns(system, hb, start, omega):
    """The start unknowns from `start` (all DOFs' coefficients or the unknowns themselves)."""
    shape = tuple(hb.unknown_shape(system))
    if start is None:
        call, _ = compiled_program(_initial_unknowns, (hb, system), "start")
        return call(hb, system).reshape(shape)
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
    max_step_omega: float = 0.02,
    turn_deg: float = 8.0,
    max_rel_change: float = 0.05,
    max_points: int = 2000,
    newton_steps: int = 12,
    tol: float = 1e-8,
    stability: bool = True,
    floquet_steps: int | None = None,
    stable_tol: float = 1e-6,
    max_turn_deg: float = 35.0,
    dof: int = 0,
    damped_start: bool = False,
    locate: bool = True,
    omega_tol: float = 1e-9,
    fold_merge: float = 2e-3,
    throw: bool = False,
) -> Branch:
    """Continue the periodic solutions of `system` in Ω over ``[omega_min, omega_max]``.

    **Arguments:**

    - `system`: any [`hypoidjax.AbstractSystem`][].
    - `omega_min`, `omega_max`: the frequency range (dimensionless for the gear pair). The
      branch ends exactly at the bound it reaches.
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
    - `step`, `min_step`, `max_step`: arclength step control in the ``(x, Ω)`` space.
    - `max_step_omega`: largest Ω-advance of one step.
    - `turn_deg`, `max_rel_change`: resolution targets per step, the tangent's turn (degrees)
      and the relative change of the solution ``‖Δx‖/‖x‖``; the step adapts to them and a step
      changing the solution by more than 3 `max_rel_change` is retried smaller.
    - `max_turn_deg`: steps turning the tangent by more than this are retried smaller
      (guards against branch jumping).
    - `max_points`: buffer size; the branch ends with ``RESULTS.max_branch_points`` if full.
    - `newton_steps`, `tol`: corrector iterations and max-norm residual tolerance.
    - `stability`, `floquet_steps`, `stable_tol`: Floquet multipliers at every point.
    - `damped_start`: solve the start point with [`hypoidjax.solve_hbm`][] (optimistix Newton
      with a Levenberg-Marquardt fallback) instead of plain Newton; costs compile time, and the
      default linear start converges with plain Newton.
    - `dof`: the DOF whose mean/RMS/max/min are stored (the gear pair has one).
    - `locate`, `omega_tol`: locate the folds, period doublings, Neimark-Sacker points and the
      RMS peak between the points to `omega_tol` in Ω ([`hypoidjax.Branch.bifurcations`][]).
    - `fold_merge`: consecutive located folds closer than this in Ω are one turning point (an
      odd cluster, kept at its extreme Ω) or none (an even cluster): the microscopic back-and-forth
      that truncation error makes at impact corners. ``0`` keeps every fold. Folds within
      ``2 fold_merge`` of a neighbouring fold are located to 1e-6 first, the merge is decided
      on them when no Ω within that tolerance could change it, and the folds it keeps are
      located again to `omega_tol` (the same points as locating every fold fully, for a third
      of the iterations at the rotor's corner folds).
    - `throw`: raise if the branch did not end successfully (default: report `result`).

    **Returns:** a [`hypoidjax.Branch`][].
    """
    return _run(dict(locals()), None)


def timed_continuation(system: AbstractSystem, omega_min: float, omega_max: float, **kwargs) -> tuple[Branch, dict]:
    """[`hypoidjax.continuation`][] with its compile and solve times measured separately.

    The three programs (the loop, the multipliers and the locator's round) are lowered and
    compiled ahead of time, then run: nothing is solved twice. With the persistent cache
    ([`hypoidjax.enable_compilation_cache`][]) `compile_s` is the time to read the entries back.
    The multipliers' and the locator's programs are compiled (or read back) in two threads
    beside the loop's (XLA releases the GIL); `compile_s` counts all three in full, so
    `compile_s + solve_s` exceeds the wall time by `overlap_s`.

    **Arguments:** as [`hypoidjax.continuation`][].

    **Returns:** ``(branch, {"compile_s": ..., "solve_s": ..., "locate_s": ..., "overlap_s": ...})``;
    `solve_s` includes the multipliers and `locate_s` (locating the bifurcations after them);
    `overlap_s` is the part of the other two programs' compile (or read) that ran beside the
    loop's.
    """
    bound = inspect.signature(continuation).bind(system, omega_min, omega_max, **kwargs)
    bound.apply_defaults()
    times: dict = {}
    return _run(dict(bound.arguments), times), times


def _locator_args(system, args, opts: _Options, omega_tol: float) -> tuple:
    """The arguments the bifurcation locator's round `_locate_round` of this branch is compiled
    for (a batch of `LOCATE_BATCH` brackets)."""
    hb = args[1]
    batch = lambda x: np.broadcast_to(np.asarray(x), (LOCATE_BATCH, *np.shape(x)))
    nu = args[5].size + 1
    u = np.zeros((LOCATE_BATCH, nu))
    ends = jax.tree_util.tree_map(batch, unknown_ends(system))
    n_mu = n_multipliers(system)
    rounds = (_blank_rounds(LOCATE_BATCH, nu, n_mu), np.zeros((LOCATE_BATCH, n_mu), complex), np.asarray(True))
    brackets = jax.device_put((u, u, batch(0), _locate_opts(hb, opts, omega_tol), ends))
    return (_frozen_like(system), hb, *brackets, *rounds)


def _multipliers_args(system, args, opts: _Options) -> tuple:
    """The arguments `_masked_multipliers` is compiled for (`LOCATE_BATCH` points)."""
    hb = args[1]
    coeffs = np.zeros((LOCATE_BATCH, *jax.eval_shape(hb.full_coeffs, system, args[5], args[4]).shape))
    return (_frozen_like(system), hb, coeffs, np.ones(LOCATE_BATCH), np.ones(LOCATE_BATCH, bool), opts.floquet_steps)


def _frozen_like(system):
    """A stand-in for `system.frozen()` (zeros of its arrays' shapes and dtypes) to compile the
    locator for before the loop has frozen the system."""
    shapes = eqx.filter_eval_shape(lambda s: s.frozen(), system)
    zeros = lambda x: jax.device_put(np.zeros(x.shape, x.dtype)) if isinstance(x, jax.ShapeDtypeStruct) else x
    return jax.tree_util.tree_map(zeros, shapes)


def _timed_program(fn, fargs: tuple, name: str):
    """The compiled `fn` for arguments `fargs` and the seconds it took to get it (compiled, or
    read back from the store: a deserialisation in XLA, 0.2-1.3 s on this CPU for these
    programs; both release the GIL)."""
    t0 = time.perf_counter()
    compiled, _ = compiled_program(fn, fargs, name)
    return compiled, time.perf_counter() - t0


def _run(p: dict, times: dict | None) -> Branch:
    """Validate, run the compiled loop, compute the multipliers, locate; with `times`, compile
    the three programs ahead of time (the locator's round and the multipliers in threads
    beside the loop's) and time them."""
    system = p["system"]
    finish = {k: p.pop(k) for k in ("locate", "omega_tol", "fold_merge", "throw")}
    args, opts = _prepare(**p)
    locate_fn = multipliers_fn = None
    traced = any(isinstance(x, jax.core.Tracer) for x in jax.tree_util.tree_leaves(args))
    if times is None:
        branch, frozen = _continue(*args, opts)
    else:
        t0 = time.perf_counter()
        with concurrent.futures.ThreadPoolExecutor(2, thread_name_prefix="hypoidjax-compile") as pool:
            pending = {}
            if opts.stability:
                margs = _multipliers_args(system, args, opts)
                pending["multipliers"] = pool.submit(_timed_program, _masked_multipliers, margs, "multipliers")
            if finish["locate"]:
                largs = _locator_args(system, args, opts, finish["omega_tol"])
                pending["locate"] = pool.submit(_timed_program, _locate_round, largs, "locate")
            loop, _ = compiled_program(_continue, (*args, opts), "continue")
            t1 = time.perf_counter()
            branch, frozen = jax.block_until_ready(loop(*args, opts))
            t2 = time.perf_counter()
            done = {name: f.result() for name, f in pending.items()}
        t2b = time.perf_counter()
        side_s = sum(s for _, s in done.values())
        multipliers_fn, locate_fn = (done[name][0] if name in done else None for name in ("multipliers", "locate"))
    if opts.stability:
        if traced:
            mu = _branch_multipliers(frozen, args[1], branch.coeffs, branch.omega, branch.n_points, opts)
        else:
            mu = _host_multipliers(frozen, branch, opts, multipliers_fn)
        branch = _with_multipliers(branch, mu, opts)
    t_mu = time.perf_counter()
    if finish["locate"]:
        branch = _locate_all(frozen, branch, opts, finish["omega_tol"], finish["fold_merge"], locate_fn, multipliers_fn)
    if times is not None:
        t3 = time.perf_counter()
        overlap = max(0.0, side_s - (t2b - t2))  # the side programs' time beside the loop's compile and run
        times.update(compile_s=t1 - t0 + side_s, solve_s=t3 - t1 - (t2b - t2), locate_s=t3 - t_mu, overlap_s=overlap)
    if finish["throw"]:
        branch = branch.result.error_if(branch, branch.result != RESULTS.successful)
    return branch


def _prepare(
    system, omega_min, omega_max, *, harmonics, samples, subharmonic, hb, formulation, start, start_omega, direction,
    step, min_step, max_step, max_step_omega, turn_deg, max_rel_change, max_points, newton_steps, tol, stability,
    floquet_steps, stable_tol, max_turn_deg, dof, damped_start,
):  # fmt: skip
    """Validated arguments ``(args, opts)`` of the compiled loop `_continue`."""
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
    for name, value in (("max_step_omega", max_step_omega), ("turn_deg", turn_deg), ("max_rel_change", max_rel_change)):
        if not (np.isfinite(value) and value > 0):
            raise ValueError(f"`{w}({name}={value!r})`: expected a finite value > 0.")
    if not 0 < turn_deg <= max_turn_deg < 180:
        raise ValueError(
            f"`{w}(turn_deg={turn_deg!r}, max_turn_deg={max_turn_deg!r})`: expected 0 < turn_deg <= max_turn_deg < 180."
        )
    check_dof(w, dof, system.ndof)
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
        step=device_array(step),
        min_step=device_array(min_step),
        max_step=device_array(max_step),
        max_step_omega=device_array(max_step_omega),
        tol=device_array(tol),
        stable_tol=device_array(stable_tol),
        cos_max_turn=device_array(np.cos(np.deg2rad(max_turn_deg))),
        turn=device_array(np.deg2rad(turn_deg)),
        max_rel_change=device_array(max_rel_change),
    )
    args = (
        system,
        hb,
        device_array(lo),
        device_array(hi),
        device_array(start_omega),
        x0,
        device_array(direction),
    )
    return args, opts
