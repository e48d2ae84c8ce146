"""Time integration of any [`hypoidjax.AbstractSystem`][]: steady state, stroboscopic (Poincaré)
output, and the largest Lyapunov exponent from the variational equation.

Everything goes through the system interface (`vector_field(t, y, Ω)` with ``y = [q, q']``),
so it works for any number of degrees of freedom. Ω is a traced argument: one compiled
function serves every frequency, and `jax.vmap` over Ω and over initial states works.

**Accuracy at the backlash switches.** The backlash force ``f̃(x̃)`` of eq 3.31a is continuous
with a kinked derivative at ``x̃ = ±1``; where drive and coast parameters differ the vector
field itself jumps at the side switch. Against a scipy DOP853 reference at ``rtol = 1e-12``
that restarts at every switch (``tests/reference.py``), starting on the attractor, the
state after 20 excitation periods agrees with it as follows (ch3 baseline: period-2
double-sided impact at Ω = 0.95, 60 switch crossings, and period 3 at Ω = 1.75; an
asymmetric pair whose vector field jumps at the side switch, rk = 0.5, rda = 2, rp = 0.9,
rg = 1.1, at Ω = 0.95; x̃ of order 1):

| solver | Ω = 0.95 | Ω = 1.75 | asymmetric | steps per period |
|---|---|---|---|---|
| ``"dopri8"``, ``rtol = atol = 1e-10`` (default) | 1.1e-8 | 5.7e-9 | 1.4e-8 | about 120 (300 asymmetric) |
| ``"dopri8"``, ``rtol = atol = 1e-9`` | 7e-8 | 4e-8 | 8e-8 | |
| ``"rk8-switch"``, 64 steps per period (default) | 6.0e-10 | 2.6e-10 | 1.6e-9 | 64 plus 2-3 per crossing |

The adaptive diffrax solvers have no event location: the error estimator sees the kink and
shrinks the step there. ``"rk8-switch"`` takes fixed eighth-order steps (a fixed fraction
of the excitation period) and ends a step on every zero of `system.switch_functions`
(``tests/test_fast_ni.py``): no step straddles a kink or a jump, so it is both more
accurate and, batched under `jax.vmap`, much faster (``benchmarks/bench_ni.py``). It needs
the system to declare its switch surfaces; a missed double crossing inside one step (a
grazing contact) is not resolved. Starting off the attractor, errors grow with the
transient's sensitivity (about 2x per period at Ω = 0.95), so compare transients over few
periods only. No smoothed backlash is offered.
"""

import dataclasses

import diffrax as dfx
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int

from .._system import AbstractSystem
from .._validation import check_array, check_frequency, check_int, check_positive


__all__ = [
    "IntegrationOptions",
    "LyapunovResult",
    "SteadyState",
    "initial_state",
    "integrate_steady_state",
    "lyapunov_exponent",
    "resolve_options",
    "steady_state",
]

_ADAPTIVE = {"dopri8": dfx.Dopri8, "tsit5": dfx.Tsit5, "dopri5": dfx.Dopri5}
_FIXED = ("rk8-switch",)
SOLVER_NAMES = (*_ADAPTIVE, *_FIXED)

_float = lambda x: jnp.asarray(x, float)


class IntegrationOptions(eqx.Module):
    """How to integrate: the solver, its tolerances or step, and the record to keep.

    One object shared by [`hypoidjax.steady_state`][], [`hypoidjax.lyapunov_exponent`][],
    [`hypoidjax.sequential_sweep`][], [`hypoidjax.bifurcation_diagram`][],
    [`hypoidjax.branch_from_state`][], the existence maps and the CLI. Fields that select
    code (solver name, counts) are static; tolerances and the step bound are array leaves.

    **Fields:**

    - `solver`: ``"dopri8"`` (default), ``"tsit5"`` or ``"dopri5"``: adaptive diffrax solvers
      with a `diffrax.PIDController`; ``"rk8-switch"``: the fixed-step eighth-order
      Dormand-Prince scheme with the steps split at every zero of `system.switch_functions`
      (the fast path for batches; see the module notes for its accuracy).
    - `rtol`, `atol`: tolerances of the adaptive solvers (> 0; unused by ``"rk8-switch"``).
    - `max_steps`: step budget of the whole run (adaptive: accepted plus rejected steps;
      ``"rk8-switch"``: steps including the ones that end at a switch); exhausting it gives
      ``result = diffrax.RESULTS.max_steps_reached``.
    - `samples_per_period`: record samples per excitation period (≥ 1).
    - `n_transient`: discarded excitation periods before the record (≥ 0).
    - `n_record`: recorded excitation periods (≥ 1).
    - `steps_per_period`: ``"rk8-switch"`` only: steps per excitation period, rounded up to a
      multiple of `samples_per_period` (≥ 1).
    - `max_step`: ``"rk8-switch"`` only: upper bound on the step in the system's time unit
      (``inf``: none); at low Ω it keeps the step a fraction of the natural period.
    - `n_locate`: ``"rk8-switch"`` only: Newton iterations (each one step) that place a step end
      on a switch surface (≥ 1).
    """

    solver: str = eqx.field(static=True, default="dopri8")
    rtol: Float[Array, ""] = eqx.field(converter=_float, default=1e-10)
    atol: Float[Array, ""] = eqx.field(converter=_float, default=1e-10)
    max_steps: int = eqx.field(static=True, default=1_000_000)
    samples_per_period: int = eqx.field(static=True, default=64)
    n_transient: int = eqx.field(static=True, default=200)
    n_record: int = eqx.field(static=True, default=50)
    steps_per_period: int = eqx.field(static=True, default=64)
    max_step: Float[Array, ""] = eqx.field(converter=_float, default=float("inf"))
    n_locate: int = eqx.field(static=True, default=4)

    def __check_init__(self):
        w = "IntegrationOptions"
        if self.solver not in SOLVER_NAMES:
            raise ValueError(f"`{w}(solver=...)` got {self.solver!r}; expected one of {list(SOLVER_NAMES)}.")
        check_positive(w, "rtol", self.rtol)
        check_positive(w, "atol", self.atol)
        check_int(w, "max_steps", self.max_steps, 1)
        check_int(w, "samples_per_period", self.samples_per_period, 1)
        check_int(w, "n_transient", self.n_transient, 0)
        check_int(w, "n_record", self.n_record, 1)
        check_int(w, "steps_per_period", self.steps_per_period, 1)
        check_array(w, "max_step", self.max_step, lambda a: a > 0, "a number > 0 (inf: no bound)")
        check_int(w, "n_locate", self.n_locate, 1)

    @property
    def fixed_step(self) -> bool:
        """Whether the solver is the fixed-step switch-splitting scheme."""
        return self.solver in _FIXED

    def replace(self, **changes) -> "IntegrationOptions":
        """A copy with some fields changed (validated again)."""
        return resolve_options("IntegrationOptions.replace", self, changes)


_FIELDS = tuple(f.name for f in dataclasses.fields(IntegrationOptions))


def resolve_options(
    where: str, options: "IntegrationOptions | None", overrides: dict, **defaults
) -> IntegrationOptions:
    """`options` (or ``IntegrationOptions(**defaults)``) with the keyword `overrides` applied.

    Functions that take an `options` argument also accept its fields as keywords; an unknown
    keyword is a ValueError naming it and `where`.
    """
    unknown = sorted(set(overrides) - set(_FIELDS))
    if unknown:
        raise ValueError(
            f"`{where}` got unexpected keyword(s) {unknown}; expected IntegrationOptions fields {list(_FIELDS)}."
        )
    if options is None:
        options = IntegrationOptions(**defaults)
    elif not isinstance(options, IntegrationOptions):
        raise ValueError(f"`{where}(options=...)` got {type(options).__name__}; expected an IntegrationOptions.")
    if not overrides:
        return options
    return IntegrationOptions(**({f: getattr(options, f) for f in _FIELDS} | overrides))


class SteadyState(eqx.Module):
    """Steady-state response at one excitation frequency (output of [`hypoidjax.steady_state`][]).

    The record starts at ``t0 = n_transient T`` (``T = system.period(Ω)``), where the
    excitation phase is zero, so `strobe` is a Poincaré section at excitation phase 0.

    **Fields:**

    - `omega`: excitation frequency Ω (dimensionless, or rad/s for a physical system).
    - `t`: sample times, shape ``(n_record samples_per_period,)``, spacing ``T/samples_per_period``.
    - `y`: states ``[q, q']`` at `t`, shape ``(n_record samples_per_period, 2 ndof)``.
    - `strobe`: states at ``t0 + k T``, ``k = 0 .. n_record - 1``, shape ``(n_record, 2 ndof)``
      (every `samples_per_period`-th row of `y`).
    - `y_final`: state at ``t0 + n_record T`` (excitation phase 0 again): the state to carry
      to the next frequency in a sweep.
    - `result`: the `diffrax.RESULTS` code of the integration; `nonfinite` also when any
      sample is not finite.
    - `num_steps`: steps taken (adaptive solvers: accepted plus rejected; ``"rk8-switch"``:
      every step, those ending at a switch included).
    - `samples_per_period`: static.
    """

    omega: Float[Array, ""]
    t: Float[Array, " n"]
    y: Float[Array, "n state"]
    y_final: Float[Array, " state"]
    result: dfx.RESULTS
    num_steps: Int[Array, ""]
    samples_per_period: int = eqx.field(static=True)

    @property
    def strobe(self) -> Float[Array, "n_record state"]:
        return self.y[:: self.samples_per_period]

    @property
    def ok(self):
        """``True`` where the integration succeeded (boolean array, works under vmap)."""
        return self.result == dfx.RESULTS.successful

    @property
    def n_record(self) -> int:
        return self.y.shape[-2] // self.samples_per_period


def initial_state(system: AbstractSystem, y0, where: str = "steady_state"):
    """``y0`` as a float array of shape ``(2 ndof,)``, or ``[system.reference_state(), 0]`` for ``None``."""
    if isinstance(y0, IntegrationOptions):
        raise ValueError(f"`{where}(y0=...)` got an IntegrationOptions; pass it as `options=...`.")
    if y0 is None:
        q0 = jnp.asarray(system.reference_state(), float)
        return jnp.concatenate([q0, jnp.zeros_like(q0)])
    y0 = jnp.asarray(y0, float)
    if y0.shape != (2 * system.ndof,):
        raise ValueError(f"`{where}(y0=...)` got shape {y0.shape}; expected ({2 * system.ndof},) = [q, q'].")
    return y0


def _adaptive_record(system, omega, y0, n_transient, options):
    period = system.period(omega)
    spp = options.samples_per_period
    t0 = n_transient * period
    n = options.n_record * spp
    dt = period / spp
    ts = t0 + jnp.arange(n) * dt
    # The end state is saved with SaveAt(t1=True), exactly at the last step: a save time
    # equal to t1 computed twice may differ by an ulp under XLA fusion (seen under vmap) and
    # diffrax refuses save times beyond t1.
    t1 = t0 + n * dt
    sol = dfx.diffeqsolve(
        dfx.ODETerm(lambda t, y, om: system.vector_field(t, y, om)),
        _ADAPTIVE[options.solver](),
        t0=0.0,
        t1=t1,
        dt0=period / 64,
        y0=y0,
        args=omega,
        saveat=dfx.SaveAt(ts=ts, t1=True),
        stepsize_controller=dfx.PIDController(rtol=options.rtol, atol=options.atol),
        max_steps=options.max_steps,
        throw=False,
    )
    steps = sol.stats["num_steps"] + sol.stats["num_rejected_steps"]
    return ts, sol.ys[:-1], sol.ys[-1], sol.result, steps


# Dormand-Prince 8(7) (diffrax's tableau): with a fixed step only the eighth-order solution is
# used; its last stage (weight 0) is not evaluated.
_TABLEAU = dfx.Dopri8.tableau
_RK_B_ALL = np.asarray(_TABLEAU.b_sol, float)
_N_STAGES = int(np.max(np.nonzero(_RK_B_ALL)[0])) + 1
_RK_C = np.concatenate([[0.0], np.asarray(_TABLEAU.c, float)])[:_N_STAGES]
_RK_A = np.zeros((_N_STAGES, _N_STAGES))
for _i, _row in enumerate(_TABLEAU.a_lower[: _N_STAGES - 1]):
    _RK_A[_i + 1, : _i + 1] = np.asarray(_row, float)
_RK_B = _RK_B_ALL[:_N_STAGES]


def _rk8_step(field, t, y, k1, h):
    """One eighth-order step of length `h` from ``(t, y)`` with ``k1 = field(t, y)``.

    The stages run in a `jax.lax.fori_loop`: `field` is traced once, which compiles a batched
    diagram about 2.5x faster than unrolled stages for about 10 % more run time.
    """
    a, c = jnp.asarray(_RK_A), jnp.asarray(_RK_C)
    ks = jnp.zeros((_N_STAGES, *y.shape), y.dtype).at[0].set(k1)

    def stage(i, ks):
        return ks.at[i].set(field(t + c[i] * h, y + h * (a[i] @ ks)))

    ks = jax.lax.fori_loop(1, _N_STAGES, stage, ks)
    return y + h * (jnp.asarray(_RK_B) @ ks)


#: Crossings located within one grid step at most (then the step is taken as it is).
_MAX_LOCATES = 8


def _hermite_root(g0, d0, g1, d1, n_iter: int = 3):
    """Root θ in [0, 1] of the cubic Hermite interpolant of ``g`` (values `g0`, `g1`, slopes
    `d0`, `d1` per unit θ) that changes sign on [0, 1]: secant start, safeguarded Newton."""
    theta = jnp.clip(g0 / jnp.where(g0 != g1, g0 - g1, 1.0), 0.0, 1.0)
    for _ in range(n_iter):
        th2, th3 = theta**2, theta**3
        h00, h10, h01, h11 = 2 * th3 - 3 * th2 + 1, th3 - 2 * th2 + theta, -2 * th3 + 3 * th2, th3 - th2
        p = h00 * g0 + h10 * d0 + h01 * g1 + h11 * d1
        dp = (6 * th2 - 6 * theta) * (g0 - g1) + (3 * th2 - 4 * theta + 1) * d0 + (3 * th2 - 2 * theta) * d1
        theta = jnp.clip(theta - p / jnp.where(dp != 0, dp, 1.0), 0.0, 1.0)
    return theta


def _switch_record(system, omega, y0, n_transient, options):
    """Fixed-step Dopri8 with every step split at the first zero of the switch functions.

    Every iteration takes exactly one eighth-order step from the current state, so that under
    `jax.vmap` no lane waits on another's event location. A lane in normal mode steps to
    the next grid point. If a switch function changes sign over that step, the lane goes
    into locating mode (the state stays where it is). Its first located step has the length
    given by the root of the cubic Hermite interpolant of ``g`` along the trial step. Each
    further one is a Newton update of the length from the previous one, with
    ``dg/dt = ∇g · q'``, `n_locate` located steps in all. The located steps aim at 1e-7 of the
    change of ``g`` over the trial step short of the surface, so that no stage of the last
    one lands on the far side where the field jumps. An explicit Euler step of twice the
    remaining distance then crosses the surface. The lane returns to normal mode towards
    the same grid point.
    """
    n = system.ndof
    period = system.period(omega)
    spp = options.samples_per_period
    n_locate = options.n_locate
    per_sample = jnp.maximum(-(-options.steps_per_period // spp), jnp.ceil(period / (spp * options.max_step))).astype(
        int
    )
    h = period / (spp * per_sample)
    n_samples = options.n_record * spp
    k_rec = (jnp.round(n_transient) * spp * per_sample).astype(int)
    k_end = k_rec + n_samples * per_sample
    field = lambda t, y: system.vector_field(t, y, omega)
    gfun = lambda t, q: jnp.atleast_1d(system.switch_functions(t, q, omega))
    n_switch = jax.eval_shape(gfun, jnp.zeros(()), y0[:n]).shape[0]

    def switches(t, y):
        """The switch functions at ``(t, y)`` and their rate along the flow."""
        if not n_switch:  # no switch surfaces: a constant function that never changes sign
            return jnp.ones(1), jnp.zeros(1)
        return jax.jvp(gfun, (t, y[:n]), (jnp.ones_like(t), y[n:]))

    def iterate(state):
        k, t, y, mode, s, j, target, tries, n_iter, result = state
        t_next = (k + 1) * h
        hh = t_next - t
        s_eval = jnp.where(mode == 0, hh, s)
        k1 = field(t, y)
        g0, d0 = switches(t, y)
        ye = _rk8_step(field, t, y, k1, s_eval)
        ge, de = switches(t + s_eval, ye)

        # Normal mode: does the step to the grid point cross a switch surface?
        crossed = (g0 >= 0) != (ge >= 0)
        theta = jnp.where(crossed, _hermite_root(g0, hh * d0, ge, hh * de), jnp.inf)
        j_first = jnp.argmin(theta)
        # A lane that located _MAX_LOCATES crossings without reaching the grid point (a
        # trajectory chattering at a surface) takes the plain step: every lane progresses.
        cross = (mode == 0) & jnp.any(crossed) & (tries < _MAX_LOCATES)
        gap = 1e-7 * jnp.abs(ge[j_first] - g0[j_first])
        # Locating mode: Newton on the step length, or (last one) land and cross.
        newton = jnp.clip(s - (ge[j] - target) / jnp.where(de[j] != 0, de[j], 1.0), 0.0, hh)
        # Land when Newton has converged to within half the gap (on the near side), or after
        # n_locate located steps.
        landing = (mode >= 1) & ((mode == n_locate) | (jnp.abs(ge[j] - target) <= 0.5 * jnp.abs(target)))
        dt_cross = 2 * jnp.abs(ge[j]) / jnp.maximum(jnp.abs(de[j]), 1e-300) + 1e-14 * (1 + jnp.abs(t))
        dt_cross = jnp.minimum(dt_cross, hh - s)
        y_land = ye + dt_cross * field(t + s, ye)
        t_land = t + s + dt_cross

        step_done = ((mode == 0) & ~cross) | landing
        arrive = ((mode == 0) & ~cross) | (landing & (t_land >= t_next))
        y_new = jnp.where(landing, y_land, jnp.where(step_done, ye, y))
        t_new = jnp.where(arrive, t_next, jnp.where(landing, t_land, t))
        k_new = jnp.where(arrive, k + 1, k)
        mode_new = jnp.where(cross, 1, jnp.where(landing | (mode == 0), 0, mode + 1))
        s_new = jnp.where(cross, jnp.clip(theta[j_first] * hh, 0.0, hh), newton)
        j_new = jnp.where(cross, j_first, j)
        target_new = jnp.where(cross, jnp.where(g0[j_first] >= 0, gap, -gap), target)

        ok = jnp.all(jnp.isfinite(y_new))
        result = dfx.RESULTS.where(ok, result, dfx.RESULTS.nonfinite)
        y_new = jnp.where(ok, y_new, y)
        tries_new = jnp.where(arrive, 0, tries + cross)
        return k_new, t_new, y_new, mode_new, s_new, j_new, target_new, tries_new, n_iter + 1, result

    def advance(state, k_target):
        def going(st):
            k, *_, n_iter, result = st
            return (k < k_target) & (n_iter < options.max_steps) & (result == dfx.RESULTS.successful)

        return jax.lax.while_loop(going, iterate, state)

    def sample(state, k_target):
        state = advance(state, k_target)
        return state, state[2]

    # One scan: to the end of the transient, then from sample to sample (the lanes of a
    # vmap wait for each other only at the sample times); the last state is the end state.
    zero = jnp.zeros((), float)
    i0 = jnp.asarray(0)
    state = (i0, zero, y0, i0, zero, i0, zero, i0, i0, dfx.RESULTS.successful)
    targets = k_rec + jnp.arange(n_samples + 1) * per_sample
    (k, _, y_end, *_, n_iter, result), ys = jax.lax.scan(sample, state, targets)
    result = dfx.RESULTS.where((k >= k_end) | (result != dfx.RESULTS.successful), result, dfx.RESULTS.max_steps_reached)
    ts = n_transient * period + jnp.arange(n_samples) * (period / spp)
    return ts, ys[:-1], y_end, result, n_iter


@eqx.filter_jit
def integrate_steady_state(system: AbstractSystem, omega, y0, n_transient, options: IntegrationOptions) -> SteadyState:
    """The compiled core of [`hypoidjax.steady_state`][], for callers that batch or scan it.

    No input checks: `y0` has shape ``(2 ndof,)`` (see [`initial_state`][]) and `n_transient`
    is a float array (traced, so one compilation serves every transient length;
    `options.n_transient` is not read). Works under `jax.vmap` and inside `jax.lax.scan`.
    """
    system = system.frozen()
    if options.fixed_step:
        ts, ys, y_final, result, steps = _switch_record(system, omega, y0, n_transient, options)
    else:
        ts, ys, y_final, result, steps = _adaptive_record(system, omega, y0, n_transient, options)
    finite = jnp.all(jnp.isfinite(ys)) & jnp.all(jnp.isfinite(y_final))
    result = dfx.RESULTS.where(finite | (result != dfx.RESULTS.successful), result, dfx.RESULTS.nonfinite)
    return SteadyState(
        omega=jnp.asarray(omega, float),
        t=ts,
        y=ys,
        y_final=y_final,
        result=result,
        num_steps=steps,
        samples_per_period=options.samples_per_period,
    )


def kernel_options(options: IntegrationOptions) -> IntegrationOptions:
    """`options` with `n_transient` set to 0, so that compiled kernels taking the transient
    length as a traced argument are shared between transient lengths."""
    return options.replace(n_transient=0) if options.n_transient else options


def steady_state(
    system: AbstractSystem, omega, y0=None, options: IntegrationOptions | None = None, **overrides
) -> SteadyState:
    """Integrate `system` at excitation frequency `omega` and keep the steady-state record.

    Integrates from ``t = 0`` (excitation phase 0) over `options.n_transient` excitation
    periods, discarded, then `options.n_record` periods sampled `options.samples_per_period`
    times each.

    **Arguments:**

    - `system`: any [`hypoidjax.AbstractSystem`][].
    - `omega`: excitation frequency Ω (scalar; traced, so no recompilation per Ω).
    - `y0`: initial state ``[q, q']`` (shape ``(2 ndof,)``); default
      ``[system.reference_state(), 0]``.
    - `options`: an [`hypoidjax.IntegrationOptions`][] (default ``IntegrationOptions()``:
      Dopri8, ``rtol = atol = 1e-10``, 200 transient and 50 recorded periods, 64 samples each).
    - further keywords named like its fields (``n_transient=...``, ``solver=...``) override
      single fields.

    **Returns:** a [`hypoidjax.SteadyState`][]; check `.ok` / `.result`. A run that exhausts
    `max_steps` has ``result = diffrax.RESULTS.max_steps_reached`` (never a silently
    truncated run).

    Works under `jax.vmap` over `omega` and `y0` (``in_axes=(None, 0, 0)``).
    """
    check_frequency("steady_state", omega)
    options = resolve_options("steady_state", options, overrides)
    y0 = initial_state(system, y0)
    n_transient = jnp.asarray(options.n_transient, float)
    return integrate_steady_state(system, jnp.asarray(omega, float), y0, n_transient, kernel_options(options))


def tangent_field(system: AbstractSystem, omega):
    """Vector field ``(t, (y, v)) -> (f(t, y; Ω), (∂f/∂y) v)`` of the state and a tangent vector.

    The variational equation as a `jax.jvp` of `system.vector_field`, so the kinks of the
    force enter as the integrator sees them; jumps (saltation) are not included.
    """

    def field(t, z, args=None):
        y, v = z
        return jax.jvp(lambda yy: system.vector_field(t, yy, omega), (y,), (v,))

    return field


@eqx.filter_jit
def _lyapunov(system, omega, y0, v0, n_periods, options):
    system = system.frozen()
    period = system.period(omega)
    term = dfx.ODETerm(tangent_field(system, omega))
    controller = dfx.PIDController(rtol=options.rtol, atol=options.atol)
    solver = _ADAPTIVE[options.solver]()

    def one_period(carry, k):
        y, v, result, steps = carry
        sol = dfx.diffeqsolve(
            term,
            solver,
            t0=k * period,
            t1=(k + 1) * period,
            dt0=period / 64,
            y0=(y, v),
            saveat=dfx.SaveAt(t1=True),
            stepsize_controller=controller,
            max_steps=options.max_steps,
            throw=False,
        )
        y1, v1 = sol.ys[0][-1], sol.ys[1][-1]
        norm = jnp.linalg.norm(v1)
        ok = jnp.isfinite(norm) & (norm > 0)
        result = dfx.RESULTS.where(result == dfx.RESULTS.successful, sol.result, result)
        result = dfx.RESULTS.where(ok | (result != dfx.RESULTS.successful), result, dfx.RESULTS.nonfinite)
        steps = steps + sol.stats["num_steps"]
        return (y1, v1 / norm, result, steps), jnp.log(norm)

    init = (y0, v0 / jnp.linalg.norm(v0), dfx.RESULTS.successful, jnp.asarray(0))
    (y_end, _, result, steps), logs = jax.lax.scan(one_period, init, jnp.arange(n_periods))
    exponent = jnp.sum(logs) / (n_periods * period)
    return LyapunovResult(exponent=exponent, log_growth=logs, y_final=y_end, result=result, num_steps=steps)


class LyapunovResult(eqx.Module):
    """Largest Lyapunov exponent (output of [`hypoidjax.lyapunov_exponent`][]).

    - `exponent`: λ₁ [1/time unit of the system: 1/t̃ in the dimensionless model].
    - `log_growth`: ``log`` of the tangent-vector growth over each excitation period
      (running means of it show convergence).
    - `y_final`: state at the end (excitation phase 0).
    - `result`: `diffrax.RESULTS`; `num_steps`: accepted steps over all periods.
    """

    exponent: Float[Array, ""]
    log_growth: Float[Array, " n"]
    y_final: Float[Array, " state"]
    result: dfx.RESULTS
    num_steps: Int[Array, ""]

    @property
    def ok(self):
        return self.result == dfx.RESULTS.successful


def lyapunov_exponent(
    system: AbstractSystem,
    omega,
    y0=None,
    options: IntegrationOptions | None = None,
    *,
    n_periods: int = 200,
    v0=None,
    max_steps_per_period: int | None = None,
    **overrides,
) -> LyapunovResult:
    """Largest Lyapunov exponent from the variational equation, renormalised every period.

    Integrates ``y' = f(t, y; Ω)`` together with the tangent ``v' = (∂f/∂y) v`` (a `jax.jvp`
    of the vector field, so the kinks of the backlash enter exactly as the integrator sees
    them), rescales ``v`` to unit length after every excitation period ``T`` and returns

    $$\\lambda_1 = \\frac{1}{N T} \\sum_{k=1}^{N} \\log \\|v(kT)\\|.$$

    Negative for a stable periodic motion (for a linear system it is the slowest modal decay
    rate ``-ζ ωn``), positive for chaos. Start from a steady state (e.g.
    ``steady_state(...).y_final``): the transient is included in the average otherwise.
    Side-switch jumps of the vector field (asymmetric pairs) add a saltation term that the
    jvp does not see; it is ignored here, as in the text's Floquet analysis.

    **Arguments:**

    - `system`, `omega`, `y0`: as for [`hypoidjax.steady_state`][] (`y0` at phase 0).
    - `options`: an [`hypoidjax.IntegrationOptions`][] with an adaptive `solver`; its `rtol`,
      `atol` and `max_steps` (here the step budget of each period) are used. Default:
      Dopri8 at ``rtol = atol = 1e-9``, 100 000 steps per period. Field keywords override it.
    - `n_periods`: number of excitation periods averaged (static).
    - `v0`: initial tangent vector; default all ones.
    - `max_steps_per_period`: the same as ``max_steps=...``.
    """
    where = "lyapunov_exponent"
    check_frequency(where, omega)
    if max_steps_per_period is not None:
        overrides["max_steps"] = max_steps_per_period
    options = resolve_options(where, options, overrides, rtol=1e-9, atol=1e-9, max_steps=100_000)
    if options.fixed_step:
        raise ValueError(
            f"`{where}(solver=...)` got {options.solver!r}; expected an adaptive solver {list(_ADAPTIVE)}."
        )
    check_int(where, "n_periods", n_periods, 1)
    y0 = initial_state(system, y0, where)
    v0 = jnp.ones_like(y0) if v0 is None else jnp.asarray(v0, float)
    if v0.shape != y0.shape:
        raise ValueError(f"`{where}(v0=...)` got shape {v0.shape}; expected {y0.shape}.")
    return _lyapunov(system, jnp.asarray(omega, float), y0, v0, n_periods, kernel_options(options))
