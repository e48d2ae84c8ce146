"""Time-integration options shared by ``sweep`` and ``simulate`` (the ``[integration]`` table).

The integrator (diffrax) is imported where a command integrates, not when the command line is
built: ``hypoidjax frf`` never integrates.
"""

import equinox as eqx
import jax
import jax.numpy as jnp

from .._solvers.analysis import detect_period, impact_class
from .._solvers.observables import record_statistics
from ._common import add_table_arguments, half_backlash, table_values


FLAGS = {
    "--solver": "solver",
    "--rtol": "rtol",
    "--atol": "atol",
    "--max-steps": "max_steps",
    "--samples": "samples_per_period",
    "--transient": "n_transient",
    "--record": "n_record",
}


def add_integration_arguments(p) -> None:
    add_table_arguments(
        p, "integration", FLAGS, "time integration (dimensionless time t̃; one excitation period is 2π/Ω)"
    )


def integration_settings(args, config) -> dict:
    """The integration options: command line over config over defaults."""
    return config.settings("integration", table_values(args, "integration"))


def integration_options(settings: dict):
    """`IntegrationOptions` from the resolved settings; a refused value names its option and key."""
    from .. import IntegrationOptions

    try:
        return IntegrationOptions(**settings)
    except ValueError as e:
        for flag, key in FLAGS.items():
            if f"({key}=" in str(e):
                raise ValueError(f"{flag} / config key 'integration.{key}': {e}") from None
        raise


def observed_steady_state(system, omega, y0, options):
    """The steady state at Ω of a system with observables, their statistics and the mesh
    coordinate's Poincaré points.

    **Arguments:** `system` (with ``observables``, e.g. a [`hypoidjax.GearedRotor`][]), `omega`
    (the solvers' Ω), `y0` (start state ``(2 ndof,)``, or ``None`` for the static equilibrium),
    `options` ([`hypoidjax.IntegrationOptions`][]).

    **Returns:** ``(state, statistics, period, impact, poincare)``: the
    [`hypoidjax.SteadyState`][]; ``{observable: {mean, rms, peak, max, min, amplitudes}}`` in
    SI (amplitudes of the first 8 mesh harmonics); the period code (0: aperiodic) detected from
    the Poincaré points below, each column scaled by its largest magnitude;
    the impact class code of the mesh deflection δ - e0 against the half backlash (0 when the
    system has no ``mesh`` component); ``(n_record, 2)``: δ - e0 [m] and its rate [m/s] at
    mesh phase 0 of every recorded period.
    """
    from .._solvers.integrate import initial_state, kernel_options

    y0 = initial_state(system, y0)
    n_transient = jnp.asarray(options.n_transient, float)
    return _observed(system, jnp.asarray(omega, float), y0, n_transient, kernel_options(options))


def _deflection_rate(system, t, y, omega):
    """``(observables, d(δ - e0)/dt [m/s])`` at one internal instant and state."""
    n = system.ndof
    q, v = y[:n], y[n:]
    delta = lambda tt, qq: system.observables(tt, qq, v, omega)["mesh_deflection"]
    _, rate = jax.jvp(delta, (t, q), (jnp.ones_like(t), v))
    return system.observables(t, q, v, omega), rate / system.seconds(1.0)


@eqx.filter_jit
def observable_signals(system, state):
    """Every observable (SI) and the mesh deflection rate [m/s] at each sample of a
    [`hypoidjax.SteadyState`][] of a system with a ``mesh_deflection`` observable."""
    return jax.vmap(lambda t, y: _deflection_rate(system, t, y, state.omega))(state.t, state.y)


@eqx.filter_jit
def _observed(system, omega, y0, n_transient, options):
    from .._solvers.integrate import integrate_steady_state

    ss = integrate_steady_state(system, omega, y0, n_transient, options)
    obs, rate = jax.vmap(lambda t, y: _deflection_rate(system, t, y, omega))(ss.t[:: ss.samples_per_period], ss.strobe)
    poincare = jnp.stack([obs["mesh_deflection"], rate], axis=1)
    b = half_backlash(system)
    if b is None:
        impact = jnp.zeros((), int)
    else:
        x = jax.vmap(lambda t, y: system.observables(t, y[: system.ndof], y[system.ndof :], omega))(ss.t, ss.y)
        impact = impact_class(x["mesh_deflection"], b)
    # the mesh coordinate's period: the free rotation of the chain may drift in the full state
    period = detect_period(poincare / jnp.max(jnp.abs(poincare), axis=0))
    return ss, record_statistics(system, ss), period, impact, poincare
