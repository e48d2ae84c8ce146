"""Post-processing of time-domain solutions: pure functions of arrays (jit- and vmap-able).

Poincaré points, period detection, spectra with lines at multiples of Ω/ν, phase planes,
the backlash impact class and the 0-1 test for chaos. None of them needs the system: they
take the samples of a [`hypoidjax.SteadyState`][] (or any arrays laid out the same way).
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int


__all__ = [
    "APERIODIC",
    "IMPACT_NAMES",
    "ResponseSummary",
    "detect_period",
    "impact_class",
    "period_label",
    "phase_plane",
    "poincare_points",
    "spectrum",
    "summarise",
    "zero_one_test",
]

#: Period code for "no period from 1 to `max_period` found".
APERIODIC = 0
#: Impact class codes → names: 0 none, 1 single, 2 double.
IMPACT_NAMES = ("none", "single", "double")


def poincare_points(strobe: Float[Array, "n state"], dof: int = 0) -> Float[Array, "n 2"]:
    """``(q, q')`` of one degree of freedom at each stroboscopic sample (excitation phase 0).

    `strobe` holds states ``[q, q']`` (e.g. `SteadyState.strobe`); `dof` picks the coordinate.
    """
    n = strobe.shape[-1] // 2
    return jnp.stack([strobe[..., dof], strobe[..., n + dof]], axis=-1)


def phase_plane(y: Float[Array, "n state"], dof: int = 0) -> tuple[Float[Array, " n"], Float[Array, " n"]]:
    """Displacement and velocity of coordinate `dof` along the dense samples: ``(q, q')``."""
    n = y.shape[-1] // 2
    return y[..., dof], y[..., n + dof]


def detect_period(
    strobe: Float[Array, "n state"],
    max_period: int = 12,
    rtol: float = 1e-5,
    atol: float = 1e-8,
) -> Int[Array, ""]:
    """Smallest period ν in ``1 .. max_period`` of a stroboscopic sequence, else `APERIODIC` (0).

    ν is accepted when ``|P_{k+ν} - P_k| <= atol + rtol · scale`` for every sample ``k`` of
    the last ``n - max_period`` ones (``scale`` = the largest ``|P|`` of any state component,
    so the test is scale-free). `max_period` is reduced to ``n // 2`` when the record is short
    so that every ν is checked over at least ``n/2`` returns. A motion that has not settled
    (still drifting at that tolerance), quasi-periodic or chaotic motion, and a period above
    `max_period` all give 0. With the default integrator tolerance (1e-10) a settled periodic
    orbit repeats to about 1e-9, well inside `rtol`.
    """
    n = strobe.shape[0]
    pmax = min(max_period, n // 2)
    if pmax < 1:
        raise ValueError(f"`detect_period(strobe=...)` needs at least 2 samples; got {n}.")
    tol = atol + rtol * jnp.max(jnp.abs(strobe))
    m = n - pmax  # same window for every candidate period
    errs = jnp.stack([jnp.max(jnp.abs(strobe[n - m :] - strobe[n - m - p : n - p])) for p in range(1, pmax + 1)])
    periodic = errs <= tol
    first = jnp.argmax(periodic)
    return jnp.where(jnp.any(periodic), first + 1, APERIODIC)


def period_label(period) -> int | str:
    """A concrete period code as the summary value: the integer ν, or ``"aperiodic"``."""
    p = int(period)
    return "aperiodic" if p == APERIODIC else p


def impact_class(x: Float[Array, " n"], half_backlash=1.0) -> Int[Array, ""]:
    """Backlash impact class from the displacement samples (eq 3.31a: contact at ``|x̃| > b``).

    With ``b`` = `half_backlash` (1 in the dimensionless model): drive-flank contact is
    ``x > b``, coast-flank contact ``x < -b``, tooth separation ``|x| <= b``.

    - 0 `none`: one flank in contact throughout (never separates), or no contact at all;
    - 1 `single`: one flank contacted, separating from it, never reaching the other flank;
    - 2 `double`: both flanks are contacted.

    Classified from the samples given: an excursion shorter than the sample spacing can be
    missed, so use enough samples per period (64 resolves the baseline's impacts).
    """
    drive = jnp.any(x > half_backlash)
    coast = jnp.any(x < -half_backlash)
    free = jnp.any(jnp.abs(x) <= half_backlash)
    return jnp.where(drive & coast, 2, jnp.where(free & (drive | coast), 1, 0)).astype(int)


def spectrum(x: Float[Array, " n"], samples_per_period: int, omega) -> tuple[Float[Array, " m"], Float[Array, " m"]]:
    """Single-sided amplitude spectrum of a record of whole excitation periods.

    **Arguments:** `x` (``n_record · samples_per_period`` uniform samples over ``n_record``
    excitation periods), `samples_per_period`, `omega` (the excitation frequency Ω).

    **Returns:** ``(frequency, amplitude)``: frequency in the unit of Ω, on the grid
    ``Ω k / n_record``, so a period-ν motion has its lines exactly at multiples of Ω/ν when ν
    divides `n_record`; amplitude of the cosine at that frequency (the mean is removed).
    """
    n = x.shape[-1]
    n_record = n // samples_per_period
    X = jnp.fft.rfft(x - jnp.mean(x, axis=-1, keepdims=True), axis=-1)
    amp = 2 * jnp.abs(X) / n
    freq = omega * jnp.arange(X.shape[-1]) / n_record
    return freq, amp


def zero_one_test(phi: Float[Array, " n"], n_c: int = 100, seed: int = 0) -> Float[Array, ""]:
    """Gottwald-Melbourne 0-1 test for chaos (correlation method), ``K ≈ 0`` regular, ``≈ 1`` chaotic.

    `phi` is an observable sampled once per excitation period (e.g. the Poincaré
    displacements). Uses `n_c` random frequencies ``c ∈ (π/5, 4π/5)`` and the median of the
    correlation coefficients of the mean-square displacement with time (Gottwald & Melbourne,
    SIAM J. Appl. Dyn. Syst. 8 (2009) 129). Needs a few hundred samples to be decisive.
    """
    n = phi.shape[0]
    if n < 100:
        raise ValueError(f"`zero_one_test(phi=...)` needs at least 100 samples; got {n}.")
    n_cut = n // 10
    c = jnp.asarray(np.random.default_rng(seed).uniform(np.pi / 5, 4 * np.pi / 5, n_c))
    j = jnp.arange(1, n + 1)
    phi_mean = jnp.mean(phi)
    phi = phi - phi_mean
    lags = jnp.arange(1, n_cut + 1)

    def k_of(cc):
        p = jnp.cumsum(phi * jnp.cos(j * cc))
        q = jnp.cumsum(phi * jnp.sin(j * cc))

        def msd(lag):
            idx = jnp.arange(n - n_cut)
            return jnp.mean((p[idx + lag] - p[idx]) ** 2 + (q[idx + lag] - q[idx]) ** 2)

        # phi has its mean removed, so the oscillatory term of the modified mean-square
        # displacement vanishes.
        m = jax.vmap(msd)(lags)
        return jnp.corrcoef(lags.astype(float), m)[0, 1]

    # A constant sequence (period 1) is regular; its round-off would otherwise look random.
    flat = jnp.std(phi) <= 1e-9 * (1 + jnp.max(jnp.abs(phi + phi_mean)))
    return jnp.where(flat, 0.0, jnp.median(jax.vmap(k_of)(c)))


class ResponseSummary(eqx.Module):
    """Scalar summary of one steady-state record (one coordinate), as a sweep stores it.

    - `mean`, `rms` (of ``q`` minus its mean), `qmax`, `qmin` over the dense samples;
    - `period`: detected period ν (1..12) or `APERIODIC` (0);
    - `impact`: impact class code (0 none, 1 single, 2 double, see [`hypoidjax.impact_class`][]).
    """

    mean: Float[Array, ""]
    rms: Float[Array, ""]
    qmax: Float[Array, ""]
    qmin: Float[Array, ""]
    period: Int[Array, ""]
    impact: Int[Array, ""]


def summarise(
    y: Float[Array, "n state"],
    samples_per_period: int,
    dof: int = 0,
    half_backlash=1.0,
    max_period: int = 12,
    period_rtol: float = 1e-5,
) -> ResponseSummary:
    """[`hypoidjax.ResponseSummary`][] of dense samples `y` (e.g. `SteadyState.y`) for coordinate `dof`."""
    q, _ = phase_plane(y, dof)
    mean = jnp.mean(q)
    return ResponseSummary(
        mean=mean,
        rms=jnp.sqrt(jnp.mean((q - mean) ** 2)),
        qmax=jnp.max(q),
        qmin=jnp.min(q),
        period=detect_period(y[::samples_per_period], max_period, rtol=period_rtol),
        impact=impact_class(q, half_backlash),
    )
