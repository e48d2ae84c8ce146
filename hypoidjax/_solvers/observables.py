"""Statistics of a system's observables on periodic solutions and time-integration records.

An observable is any output a system computes from one instant, ``observables(t, q, q', Ω)
-> dict[str, scalar]`` (for the geared rotor: mesh force F_m [N], dynamic transmission error
[m], each bearing's axial / radial / moment reaction). Per observable ``s(t)`` over the
record:

- `mean`: the time average ``s̄``;
- `rms`: the RMS of ``s - s̄`` (for F_m this is the **dynamic mesh force**, what the seed's
  "Dynamic mesh force (N)" axes show);
- `peak`: ``max |s - s̄|``;
- `max`, `min`: the extremes of ``s``;
- `amplitudes`: ``(R,)`` amplitudes ``sqrt(a_r² + b_r²)`` of harmonics r = 1..R of the
  record's fundamental (the response fundamental ``Ω/ν`` for a harmonic-balance solution,
  the excitation frequency for an NI record).

Harmonic-balance solutions are sampled at `n_samples` equally spaced instants of the period
from their full coefficients ``(2R+1, ndof)``; NI records use their own samples.
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._fourier import basis, derivative_matrix
from .._system import AbstractSystem
from .hbm import HarmonicBalance


def _observables_fn(system, observables):
    if observables is not None:
        return observables
    fn = getattr(system, "observables", None)
    if fn is None:
        raise ValueError(
            f"{type(system).__name__} has no `observables`; pass `observables=` (a function of (t, q, v, omega))."
        )
    return fn


def _statistics(values, n_harmonics: int, period_samples: int):
    """Statistics of uniformly sampled signals `values` ``(n,)``; harmonics of ``n / period_samples`` cycles."""
    n = values.shape[0]
    mean = jnp.mean(values)
    dev = values - mean
    phase = 2 * np.pi * np.arange(n) / period_samples
    r = np.arange(1, n_harmonics + 1)
    c = np.cos(phase[:, None] * r[None, :]) * (2.0 / n)
    s = np.sin(phase[:, None] * r[None, :]) * (2.0 / n)
    amp = jnp.sqrt((values @ c) ** 2 + (values @ s) ** 2)
    return {
        "mean": mean,
        "rms": jnp.sqrt(jnp.mean(dev**2)),
        "peak": jnp.max(jnp.abs(dev)),
        "max": jnp.max(values),
        "min": jnp.min(values),
        "amplitudes": amp,
    }


def sample_solution(hb: HarmonicBalance, coeffs_full, omega, n_samples: int):
    """``(t, q, q')`` at `n_samples` instants of the period from full coefficients ``(2R+1, ndof)``."""
    w = hb.fundamental(omega)
    phase = 2 * np.pi * np.arange(n_samples) / n_samples
    e = jnp.asarray(basis(phase, hb.n_harmonics))
    d = jnp.asarray(derivative_matrix(hb.n_harmonics))
    return jnp.asarray(phase) / w, e @ coeffs_full, w * (e @ (d @ coeffs_full))


@eqx.filter_jit
def observable_statistics(
    system: AbstractSystem, hb: HarmonicBalance, coeffs_full, omega, *, n_samples: int | None = None, observables=None
) -> dict:
    """Per observable: `mean`, `rms` (of signal − mean), `peak` (max |signal − mean|), `max`, `min`, `amplitudes`.

    **Arguments:**

    - `system`, `hb`: the system and the discretisation of the solution.
    - `coeffs_full`: ``(2R+1, ndof)`` coefficients of all DOFs (``hb.full_coeffs`` or
      `Branch.coeffs[i]`); `omega`: Ω.
    - `n_samples`: instants per period (default ``4 hb.n_samples``).
    - `observables`: a function ``(t, q, v, omega) -> dict`` (default ``system.observables``).

    Returns ``{name: {statistic: array}}``; amplitudes of harmonics 1..R of ``Ω/ν``. Works
    under `jax.vmap` over `coeffs_full` and `omega`.
    """
    fn = _observables_fn(system, observables)
    n = n_samples or 4 * hb.n_samples
    t, q, v = sample_solution(hb, jnp.asarray(coeffs_full, float), jnp.asarray(omega, float), n)
    sig = jax.vmap(fn, in_axes=(0, 0, 0, None))(t, q, v, jnp.asarray(omega, float))
    return {k: _statistics(val, hb.n_harmonics, n) for k, val in sig.items()}


def branch_statistics(system: AbstractSystem, branch, *, n_samples: int | None = None, observables=None) -> dict:
    """[`observable_statistics`][] at every valid point of a [`hypoidjax.Branch`][] (NumPy, length `n_points`)."""
    from .._cache import compiled_program

    n = int(branch.n_points)
    coeffs, omega = jax.device_put((np.asarray(branch.coeffs)[:n], np.asarray(branch.omega)[:n]))  # no eager slices
    args = (system, branch.hb, coeffs, omega, n_samples, observables)
    call, _ = compiled_program(_branch_stats, args, "statistics", ahead=False)  # a repeated CLI run reads it back
    return jax.tree.map(np.asarray, call(*args))


@eqx.filter_jit
def _branch_stats(system, hb, coeffs, omega, n_samples, observables):
    return jax.vmap(lambda c, w: observable_statistics(system, hb, c, w, n_samples=n_samples, observables=observables))(
        coeffs, omega
    )


@eqx.filter_jit
def record_statistics(system: AbstractSystem, record, *, subharmonic: int = 1, n_harmonics: int = 8, observables=None):
    """The same statistics for a time-integration record ([`hypoidjax.SteadyState`][]).

    The record covers `n_record` excitation periods with `samples_per_period` samples each;
    amplitudes are of harmonics 1..`n_harmonics` of ``Ω/subharmonic``.
    """
    fn = _observables_fn(system, observables)
    n = system.ndof
    sig = jax.vmap(fn, in_axes=(0, 0, 0, None))(record.t, record.y[:, :n], record.y[:, n:], record.omega)
    spp = record.samples_per_period * subharmonic
    m = (record.t.shape[0] // spp) * spp
    return {k: _statistics(val[:m], n_harmonics, spp) for k, val in sig.items()}
