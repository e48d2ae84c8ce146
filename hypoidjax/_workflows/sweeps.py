"""Frequency sweeps by time integration: sequential (hysteresis) and batched (bifurcation diagrams).

- [`hypoidjax.sequential_sweep`][] steps through Ω in the order given (up or down) with
  `jax.lax.scan`, starting each frequency from the end state of the previous one, so jumps and
  coexisting solutions show as in Figs 4.2, 4.8 and 4.10.
- [`hypoidjax.bifurcation_diagram`][] integrates every Ω from several initial states at once
  (`jax.vmap`), optionally sharded over devices along Ω (`jax.sharding`).

Both return a [`hypoidjax.SweepResult`][]: per Ω the summary of one coordinate (mean, rms of
the coordinate minus its mean, max, min, detected period, impact class), its Poincaré points
and the end state. Both work for any [`hypoidjax.AbstractSystem`][] and never import a
concrete one.
"""

from collections.abc import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, Int

from .._solvers.analysis import IMPACT_NAMES, period_label, poincare_points, summarise
from .._solvers.integrate import (
    IntegrationOptions,
    initial_state,
    integrate_steady_state,
    kernel_options,
    resolve_options,
)
from .._system import AbstractSystem
from .._validation import check_frequency, check_int, check_positive


__all__ = ["SweepResult", "bifurcation_diagram", "class_changes", "frequency_grid", "sequential_sweep"]


class SweepResult(eqx.Module):
    """Per-frequency steady-state summaries of a sweep (leading axes: Ω, then initial state
    for a bifurcation diagram).

    - `omega`: excitation frequencies Ω.
    - `mean`, `rms`, `qmax`, `qmin`: of the summarised coordinate over the recorded periods
      (`rms` of the coordinate minus its mean).
    - `period`: detected period ν in 1..12, or 0 (`APERIODIC`).
    - `impact`: 0 none, 1 single, 2 double (see [`hypoidjax.impact_class`][]).
    - `poincare`: ``(q, q')`` at excitation phase 0 for each recorded period, shape
      ``(..., n_record, 2)``.
    - `y_final`: end state at each Ω (phase 0).
    - `ok`: integration succeeded; every other field is meaningless where `ok` is False.
    - `num_steps`: integrator steps at each Ω.
    """

    omega: Float[Array, "*batch"]
    mean: Float[Array, "*batch"]
    rms: Float[Array, "*batch"]
    qmax: Float[Array, "*batch"]
    qmin: Float[Array, "*batch"]
    period: Int[Array, "*batch"]
    impact: Int[Array, "*batch"]
    poincare: Float[Array, "*batch n_record 2"]
    y_final: Float[Array, "*batch state"]
    ok: Bool[Array, "*batch"]
    num_steps: Int[Array, "*batch"]

    def rows(self) -> list[dict]:
        """One dict per frequency (1-D sweeps): the CSV columns, with period as int or
        ``"aperiodic"`` and impact as its name; failed points have ``ok = False``."""
        out = []
        for i in range(np.asarray(self.omega).shape[0]):
            out.append(
                dict(
                    omega=float(self.omega[i]),
                    mean=float(self.mean[i]),
                    rms=float(self.rms[i]),
                    xmax=float(self.qmax[i]),
                    xmin=float(self.qmin[i]),
                    period=period_label(self.period[i]),
                    impact=IMPACT_NAMES[int(self.impact[i])],
                    ok=bool(self.ok[i]),
                )
            )
        return out


def frequency_grid(omega_min: float, omega_max: float, step: float, direction: str = "up") -> np.ndarray:
    """Ω from `omega_min` to `omega_max` (both included when `step` divides the range) in
    steps of `step`, ascending for ``direction="up"`` and descending for ``"down"``."""
    check_positive("frequency_grid", "step", step)
    check_positive("frequency_grid", "omega_min", omega_min)
    if not omega_max > omega_min:
        raise ValueError(f"`frequency_grid(omega_max=...)` got {omega_max!r}; expected > omega_min = {omega_min!r}.")
    if direction not in ("up", "down"):
        raise ValueError(f"`frequency_grid(direction=...)` got {direction!r}; expected 'up' or 'down'.")
    n = int(np.floor((omega_max - omega_min) / step + 1e-9)) + 1
    grid = omega_min + step * np.arange(n)
    return grid if direction == "up" else grid[::-1]


class _PointSettings(eqx.Module):
    """What one sweep point needs besides Ω and the start state."""

    options: IntegrationOptions
    n_transient: Float[Array, ""]
    dof: int = eqx.field(static=True)
    half_backlash: Float[Array, ""]


def _point(system, omega, y0, settings: _PointSettings) -> SweepResult:
    """Steady state at one Ω → its SweepResult fields."""
    spp = settings.options.samples_per_period
    ss = integrate_steady_state(system, omega, y0, settings.n_transient, settings.options)
    s = summarise(ss.y, spp, dof=settings.dof, half_backlash=settings.half_backlash)
    return SweepResult(
        omega=ss.omega,
        mean=s.mean,
        rms=s.rms,
        qmax=s.qmax,
        qmin=s.qmin,
        period=s.period,
        impact=s.impact,
        poincare=poincare_points(ss.strobe, settings.dof),
        y_final=ss.y_final,
        ok=ss.ok,
        num_steps=ss.num_steps,
    )


@eqx.filter_jit
def _scan_sweep(system, omegas, y0, settings):
    system = system.frozen()

    def body(y, omega):
        r = _point(system, omega, y, settings)
        # Carry the end state; after a failed point restart from the last good state.
        return jnp.where(r.ok, r.y_final, y), r

    return jax.lax.scan(body, y0, omegas)


#: Sweep defaults: fewer recorded periods than a single steady state.
SWEEP_DEFAULTS = dict(n_record=24)


def _settings(where, system, options, overrides, dof, half_backlash) -> _PointSettings:
    options = resolve_options(where, options, overrides, **SWEEP_DEFAULTS)
    check_int(where, "dof", dof, 0)
    if dof >= system.ndof:
        raise ValueError(f"`{where}(dof=...)` got {dof}; expected < ndof = {system.ndof}.")
    return _PointSettings(
        options=kernel_options(options),
        n_transient=jnp.asarray(options.n_transient, float),
        dof=dof,
        half_backlash=jnp.asarray(half_backlash, float),
    )


def _frequencies(where: str, omegas):
    """`omegas` as a float array after checking it: non-empty, 1-D, every Ω finite and > 0."""
    omegas = jnp.asarray(omegas, float)
    if omegas.ndim != 1 or omegas.shape[0] < 1:
        raise ValueError(f"`{where}(omegas=...)` got shape {omegas.shape}; expected a non-empty 1-D array.")
    return check_frequency(where, omegas, "omegas")


def _concat(results: list[SweepResult], n: int) -> SweepResult:
    return jax.tree.map(lambda *a: jnp.concatenate(a)[:n], *results)


def sequential_sweep(
    system: AbstractSystem,
    omegas,
    y0=None,
    options: IntegrationOptions | None = None,
    *,
    dof: int = 0,
    half_backlash: float = 1.0,
    chunk_size: int | None = None,
    callback: Callable[[int, int], None] | None = None,
    **overrides,
) -> SweepResult:
    """Sequential frequency sweep: each Ω starts from the end state of the previous one.

    Pass `omegas` ascending for a sweep up, descending for a sweep down (see
    [`hypoidjax.frequency_grid`][]). Each point integrates `n_transient` discarded and
    `n_record` recorded excitation periods (as [`hypoidjax.steady_state`][]).

    **Arguments:**

    - `system`, `omegas` (1-D), `y0` (start state of the first Ω; default as `steady_state`).
    - `options`: an [`hypoidjax.IntegrationOptions`][]; default ``IntegrationOptions(n_record=24)``.
      Keywords named like its fields (``n_transient=150``, ``solver="rk8-switch"``) override it.
    - `dof`: the coordinate summarised; `half_backlash`: the contact threshold of the impact
      class (1 in the dimensionless model).
    - `chunk_size`: the sweep runs as ``ceil(n/chunk_size)`` calls of one compiled scan of
      `chunk_size` points (the last chunk padded by repeating its last Ω, the padding
      dropped), and `callback(done, total)` is called after each.

    **Returns:** a [`hypoidjax.SweepResult`][] with leading axis Ω in the order given.
    """
    where = "sequential_sweep"
    settings = _settings(where, system, options, overrides, dof, half_backlash)
    omegas = _frequencies(where, omegas)
    y = initial_state(system, y0, where)
    n = omegas.shape[0]
    if chunk_size is None:
        _, res = _scan_sweep(system, omegas, y, settings)
        if callback is not None:
            callback(n, n)
        return res
    check_int(where, "chunk_size", chunk_size, 1)
    n_chunks = -(-n // chunk_size)
    padded = jnp.concatenate([omegas, jnp.full(n_chunks * chunk_size - n, omegas[-1])])
    parts = []
    for c in range(n_chunks):
        y, part = _scan_sweep(system, padded[c * chunk_size : (c + 1) * chunk_size], y, settings)
        parts.append(part)
        if callback is not None:
            callback(min((c + 1) * chunk_size, n), n)
    return _concat(parts, n)


def bifurcation_diagram(
    system: AbstractSystem,
    omegas,
    y0s,
    options: IntegrationOptions | None = None,
    *,
    dof: int = 0,
    half_backlash: float = 1.0,
    devices=None,
    **overrides,
) -> SweepResult:
    """Bifurcation diagram: every Ω from every initial state, all at once (`jax.vmap`).

    **Arguments:** as [`hypoidjax.sequential_sweep`][], plus

    - `y0s`: initial states, shape ``(n_ic, 2 ndof)`` (the same for every Ω) or
      ``(n_omega, n_ic, 2 ndof)``.
    - `devices`: a sequence of `jax.Device`s to shard the Ω axis over (e.g. `jax.devices()`);
      Ω is padded to a multiple of the device count and the padding dropped. Default: no
      sharding.

    For many points, ``solver="rk8-switch"`` (fixed steps split at the switches) is much
    faster than the adaptive default; see [`hypoidjax.IntegrationOptions`][].

    **Returns:** a [`hypoidjax.SweepResult`][] with leading axes ``(n_omega, n_ic)``; plot
    `poincare[..., 0]` against `omega` for the diagram.
    """
    where = "bifurcation_diagram"
    settings = _settings(where, system, options, overrides, dof, half_backlash)
    omegas = _frequencies(where, omegas)
    y0s = jnp.asarray(y0s, float)
    n, state = omegas.shape[0], 2 * system.ndof
    if y0s.ndim == 2:
        y0s = jnp.broadcast_to(y0s, (n, *y0s.shape))
    if y0s.ndim != 3 or y0s.shape[0] != n or y0s.shape[2] != state:
        raise ValueError(f"`{where}(y0s=...)` got shape {y0s.shape}; expected (n_ic, {state}) or ({n}, n_ic, {state}).")
    if devices is not None and len(devices) > 1:
        from jax.sharding import Mesh, NamedSharding, PartitionSpec

        n_dev = len(devices)
        pad = (-n) % n_dev
        omegas = jnp.concatenate([omegas, jnp.full(pad, omegas[-1])])
        y0s = jnp.concatenate([y0s, jnp.broadcast_to(y0s[-1:], (pad, *y0s.shape[1:]))])
        mesh = Mesh(np.asarray(devices), ("omega",))
        omegas = jax.device_put(omegas, NamedSharding(mesh, PartitionSpec("omega")))
        y0s = jax.device_put(y0s, NamedSharding(mesh, PartitionSpec("omega", None, None)))
    res = _batched(system, omegas, y0s, settings)
    return jax.tree.map(lambda a: a[:n], res)


@eqx.filter_jit
def _batched(system, omegas, y0s, settings):
    system = system.frozen()
    per_ic = jax.vmap(lambda om, y0: _point(system, om, y0, settings), in_axes=(None, 0))
    return jax.vmap(per_ic, in_axes=(0, 0))(omegas, y0s)


def class_changes(result: SweepResult) -> list[float]:
    """Ω (midpoints between neighbours, in sweep order) where the motion class
    ``(period, impact)`` changes along a 1-D sweep; failed points are skipped."""
    om = np.asarray(result.omega)
    key = list(zip(np.asarray(result.period).tolist(), np.asarray(result.impact).tolist()))
    ok = np.asarray(result.ok)
    idx = [i for i in range(len(om)) if ok[i]]
    out = []
    for a, b in zip(idx[:-1], idx[1:]):
        if key[a] != key[b]:
            out.append(0.5 * (om[a] + om[b]))
    return out
