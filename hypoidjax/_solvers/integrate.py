"""Time integration of any [`hypoidjax.AbstractSystem`][]: steady state, stroboscopic (Poincaré)
output, and the largest Lyapunov exponent from the variational equation.

Everything goes through the system interface (`vector_field(t, y, Ω)` with ``y = [q, q']``),
so it works for any number of degrees of freedom. Ω is a traced argument: one compiled
function serves every frequency, and `jax.vmap` over Ω and over initial states works.

**Accuracy at the backlash switches.** The backlash force ``f̃(x̃)`` of eq 3.31a is continuous
with a kinked derivative at ``x̃ = ±1``; where drive and coast parameters differ the vector
field itself jumps at the side switch. The default integrator (`diffrax.Dopri8` with a
`diffrax.PIDController`, ``rtol = atol = 1e-10``) has no event location: its error
estimator sees the kink and shrinks the step there. Against a scipy DOP853 reference at
``rtol = 1e-12`` that restarts at every switch ([`hypoidjax.scipy_reference`][],
``tests/test_integrate.py``), starting on the attractor, the state after 20 excitation
periods agrees to 9e-9 (ch3 baseline, period-2 double-sided impact at Ω = 0.95, 60 switch
crossings), 5e-9 (period-3 at Ω = 1.75) and 1.3e-8 for an asymmetric pair whose vector field
jumps at the side switch (rk = 0.5, rda = 2, rp = 0.9, rg = 1.1), with x̃ of order 1; at
``rtol = 1e-9`` the errors are 7e-8, 4e-8, 8e-8 (`diffrax.Tsit5` at 1e-9: 7e-7, 4e-7, 1.3e-6).
About 120 steps per excitation period (300 for the asymmetric pair). Starting off the
attractor, errors grow with the transient's sensitivity (about 2x per period at Ω = 0.95), so
compare transients over few periods only. No smoothed
backlash is offered.
"""

import diffrax as dfx
import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Float, Int

from .._system import AbstractSystem
from .._validation import check_int, check_positive


__all__ = ["LyapunovResult", "SteadyState", "lyapunov_exponent", "scipy_reference", "steady_state"]


def integrator_solver(name: str = "dopri8") -> dfx.AbstractAdaptiveSolver:
    """The diffrax solver behind a name: ``"dopri8"`` (default), ``"tsit5"`` or ``"dopri5"``."""
    solvers = {"dopri8": dfx.Dopri8, "tsit5": dfx.Tsit5, "dopri5": dfx.Dopri5}
    try:
        return solvers[name]()
    except KeyError:
        raise ValueError(f"`integrator_solver(name=...)` got {name!r}; expected one of {sorted(solvers)}.") from None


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
    - `num_steps`: accepted plus rejected steps taken.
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


def _options(where, n_transient, n_record, samples_per_period, rtol, atol, max_steps):
    check_int(where, "n_transient", n_transient, 0)
    check_int(where, "n_record", n_record, 1)
    check_int(where, "samples_per_period", samples_per_period, 1)
    check_int(where, "max_steps", max_steps, 1)
    check_positive(where, "rtol", rtol)
    check_positive(where, "atol", atol)


def _term(system: AbstractSystem) -> dfx.ODETerm:
    return dfx.ODETerm(lambda t, y, omega: system.vector_field(t, y, omega))


def _initial_state(system: AbstractSystem, y0):
    if y0 is None:
        q0 = jnp.asarray(system.reference_state(), float)
        return jnp.concatenate([q0, jnp.zeros_like(q0)])
    y0 = jnp.asarray(y0, float)
    if y0.shape != (2 * system.ndof,):
        raise ValueError(f"`steady_state(y0=...)` got shape {y0.shape}; expected ({2 * system.ndof},) = [q, q'].")
    return y0


@eqx.filter_jit
def _steady_state(system, omega, y0, n_transient, n_record, samples_per_period, rtol, atol, max_steps, solver):
    period = system.period(omega)
    t0 = n_transient * period
    n = n_record * samples_per_period
    dt = period / samples_per_period
    ts = t0 + jnp.arange(n) * dt
    # The end state is saved with SaveAt(t1=True), exactly at the last step: a save time
    # equal to t1 computed twice may differ by an ulp under XLA fusion (seen under vmap) and
    # diffrax refuses save times beyond t1.
    t1 = t0 + n * dt
    sol = dfx.diffeqsolve(
        _term(system),
        solver,
        t0=0.0,
        t1=t1,
        dt0=period / 64,
        y0=y0,
        args=omega,
        saveat=dfx.SaveAt(ts=ts, t1=True),
        stepsize_controller=dfx.PIDController(rtol=rtol, atol=atol),
        max_steps=max_steps,
        throw=False,
    )
    ys = sol.ys
    finite = jnp.all(jnp.isfinite(ys))
    result = dfx.RESULTS.where(finite | (sol.result != dfx.RESULTS.successful), sol.result, dfx.RESULTS.nonfinite)
    return SteadyState(
        omega=jnp.asarray(omega, float),
        t=ts,
        y=ys[:-1],
        y_final=ys[-1],
        result=result,
        num_steps=sol.stats["num_steps"] + sol.stats["num_rejected_steps"],
        samples_per_period=samples_per_period,
    )


def steady_state(
    system: AbstractSystem,
    omega,
    y0=None,
    *,
    n_transient: int = 200,
    n_record: int = 50,
    samples_per_period: int = 64,
    rtol: float = 1e-10,
    atol: float = 1e-10,
    max_steps: int = 1_000_000,
    solver: str = "dopri8",
) -> SteadyState:
    """Integrate `system` at excitation frequency `omega` and keep the steady-state record.

    Integrates from ``t = 0`` (excitation phase 0) over ``n_transient`` excitation periods,
    discarded, then ``n_record`` periods sampled `samples_per_period` times each.

    **Arguments:**

    - `system`: any [`hypoidjax.AbstractSystem`][].
    - `omega`: excitation frequency Ω (scalar; traced, so no recompilation per Ω).
    - `y0`: initial state ``[q, q']`` (shape ``(2 ndof,)``); default
      ``[system.reference_state(), 0]``.
    - `n_transient`, `n_record`, `samples_per_period`: static integer counts.
    - `rtol`, `atol`: `diffrax.PIDController` tolerances.
    - `max_steps`: step budget of the whole run; exhausting it gives
      ``result = diffrax.RESULTS.max_steps_reached`` (never a silently truncated run).
    - `solver`: ``"dopri8"`` (default), ``"tsit5"`` or ``"dopri5"``.

    **Returns:** a [`hypoidjax.SteadyState`][]; check `.ok` / `.result`.

    Works under `jax.vmap` over `omega` and `y0` (``in_axes=(None, 0, 0)``).
    """
    _options("steady_state", n_transient, n_record, samples_per_period, rtol, atol, max_steps)
    y0 = _initial_state(system, y0)
    return _steady_state(
        system,
        jnp.asarray(omega, float),
        y0,
        jnp.asarray(n_transient, float),  # traced: no recompilation per transient length
        n_record,
        samples_per_period,
        rtol,
        atol,
        max_steps,
        integrator_solver(solver),
    )


@eqx.filter_jit
def _lyapunov(system, omega, y0, v0, n_periods, rtol, atol, max_steps, solver):
    period = system.period(omega)

    def augmented(t, z, args):
        y, v = z
        f = lambda yy: system.vector_field(t, yy, omega)
        dy, dv = jax.jvp(f, (y,), (v,))
        return dy, dv

    term = dfx.ODETerm(augmented)
    controller = dfx.PIDController(rtol=rtol, atol=atol)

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
            max_steps=max_steps,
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
    *,
    n_periods: int = 200,
    v0=None,
    rtol: float = 1e-9,
    atol: float = 1e-9,
    max_steps_per_period: int = 100_000,
    solver: str = "dopri8",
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
    - `n_periods`: number of excitation periods averaged (static).
    - `v0`: initial tangent vector; default all ones.
    - `rtol`, `atol`, `max_steps_per_period`, `solver`: integrator options.
    """
    where = "lyapunov_exponent"
    check_int(where, "n_periods", n_periods, 1)
    check_int(where, "max_steps_per_period", max_steps_per_period, 1)
    check_positive(where, "rtol", rtol)
    check_positive(where, "atol", atol)
    y0 = _initial_state(system, y0)
    v0 = jnp.ones_like(y0) if v0 is None else jnp.asarray(v0, float)
    if v0.shape != y0.shape:
        raise ValueError(f"`lyapunov_exponent(v0=...)` got shape {v0.shape}; expected {y0.shape}.")
    return _lyapunov(
        system,
        jnp.asarray(omega, float),
        y0,
        v0,
        n_periods,
        rtol,
        atol,
        max_steps_per_period,
        integrator_solver(solver),
    )


def scipy_reference(fun, y0, t_eval, *, switches=(), rtol=1e-12, atol=1e-12, method="DOP853"):
    """Tight-tolerance reference solution with `scipy.integrate.solve_ivp`, restarted at switches.

    The integration is stopped at every crossing of a switching surface ``y[i] = value`` (an
    event, located to machine precision) and restarted there, so no step straddles a kink or
    a jump of the vector field. Used to measure the accuracy of [`hypoidjax.steady_state`][].
    Needs scipy (a test dependency); NumPy in, NumPy out.

    **Arguments:**

    - `fun`: ``fun(t, y) -> dy/dt`` on NumPy arrays.
    - `y0`: initial state at ``t_eval[0]``.
    - `t_eval`: increasing output times.
    - `switches`: ``(index, value)`` pairs: the surfaces ``y[index] = value``.
    - `rtol`, `atol`, `method`: passed to `solve_ivp`.

    **Returns:** ``(ys, n_events)``: states at `t_eval` (``len(t_eval) x len(y0)``) and the
    number of switch crossings met.
    """
    import numpy as np
    from scipy.integrate import solve_ivp

    def event(i, v):
        e = lambda t, y: y[i] - v
        e.terminal = True
        return e

    events = [event(i, v) for i, v in switches]
    t_eval = np.asarray(t_eval, float)
    t, y = float(t_eval[0]), np.asarray(y0, float)
    out = [y]
    n_events = 0
    k = 1
    while k < len(t_eval):
        sol = solve_ivp(
            fun, (t, t_eval[-1]), y, method=method, rtol=rtol, atol=atol, events=events or None, dense_output=True
        )
        if not sol.success:
            raise RuntimeError(f"scipy reference failed at t={t}: {sol.message}")
        t_stop = sol.t[-1]
        while k < len(t_eval) and t_eval[k] <= t_stop:
            out.append(sol.sol(t_eval[k]))
            k += 1
        if sol.status == 1:  # an event: restart just past the surface
            n_events += 1
            t, y = t_stop, sol.y[:, -1]
            # Step over the surface so the restart does not re-detect it at t.
            dt = 1e-13 * max(1.0, abs(t))
            y = y + dt * np.asarray(fun(t, y))
            t = t + dt
        else:
            break
    return np.stack(out), n_events
