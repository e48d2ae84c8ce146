"""Periodic Fourier series and the harmonic-coefficient layout used everywhere.

**Layout (the seed's, eq 3.2ff).** A real periodic signal with fundamental frequency $w$ is

$$x(t) = x_1 + \\sum_{a=1}^{A} \\big(x_{2a} \\cos(a w t) + x_{2a+1} \\sin(a w t)\\big),$$

stored as the array ``[x_1, x_2, x_3, ..., x_{2A}, x_{2A+1}]`` = ``[mean, cos 1, sin 1, ...,
cos A, sin A]`` (zero-based: index 0 is the mean, ``2a-1`` the cosine and ``2a`` the sine of
harmonic ``a``). Harmonic-balance unknowns use the same layout along their first axis, one
column per degree of freedom.
"""

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from ._host import float_array
from ._validation import check_finite


def n_coeffs(n_harmonics: int) -> int:
    """Length of a coefficient vector with `n_harmonics` harmonics: ``2 R + 1``."""
    return 2 * n_harmonics + 1


def basis(phase, n_harmonics: int):
    """``[1, cos φ, sin φ, cos 2φ, sin 2φ, ...]`` at each phase φ (radians), shape ``(..., 2R+1)``.

    A NumPy `phase` gives a NumPy result (constant matrices built at trace time); anything else
    is computed with `jax.numpy`.
    """
    xp = np if isinstance(phase, (np.ndarray, float, int)) else jnp
    phase = xp.asarray(phase, dtype=float)
    r = xp.arange(1, n_harmonics + 1, dtype=float)
    arg = phase[..., None] * r
    cs = xp.stack([xp.cos(arg), xp.sin(arg)], axis=-1).reshape(*phase.shape, 2 * n_harmonics)
    return xp.concatenate([xp.ones((*phase.shape, 1)), cs], axis=-1)


def derivative_matrix(n_harmonics: int) -> np.ndarray:
    """``D`` with ``coeffs(dx/dφ) = D @ coeffs(x)`` in the layout above (block rotation)."""
    m = n_coeffs(n_harmonics)
    d = np.zeros((m, m))
    for r in range(1, n_harmonics + 1):
        c, s = 2 * r - 1, 2 * r
        d[c, s] = r  # d/dφ (b sin rφ) = r b cos rφ
        d[s, c] = -r  # d/dφ (a cos rφ) = -r a sin rφ
    return d


def series_value(coeffs, phase, derivative: int = 0):
    """``f(φ)`` (or its `derivative`-th derivative) of the coefficients ``[mean, cos 1, sin 1, ...]``.

    What `FourierSeries.__call__` evaluates, without building a module: code that runs under a
    trace (forces inside the solvers) calls it directly, because a module built there validates
    its traced coefficients with a runtime check (a host callback, which the program cache
    cannot serialise).
    """
    c = jnp.asarray(coeffs, float)
    a = (c.shape[0] - 1) // 2
    if derivative:
        c = jnp.asarray(np.linalg.matrix_power(derivative_matrix(a), derivative)) @ c
    return basis(jnp.asarray(phase, float), a) @ c


class FourierSeries(eqx.Module):
    """A periodic function of phase φ (radians), ``f(φ) = c0 + Σ (c_{2a-1} cos aφ + c_{2a} sin aφ)``.

    For a mesh parameter the phase is the mesh phase ``Ω t`` (dimensionless model) or
    ``ω t`` (physical model). Any number of harmonics; the length of `coeffs` must be odd.

    **Arguments:**

    - `coeffs`: ``[mean, cos 1, sin 1, ..., cos A, sin A]`` in the signal's own unit.
    """

    coeffs: Float[Array, " ncoeff"] = eqx.field(converter=float_array)

    def __check_init__(self):
        if self.coeffs.ndim != 1 or self.coeffs.shape[0] % 2 != 1:
            raise ValueError(
                f"`FourierSeries(coeffs=...)` got shape {self.coeffs.shape}; expected a 1-D "
                "array of odd length [mean, cos 1, sin 1, ...]."
            )
        check_finite("FourierSeries", "coeffs", self.coeffs)

    @classmethod
    def constant(cls, value: float) -> "FourierSeries":
        return cls([value])

    @classmethod
    def from_harmonics(cls, mean=0.0, cos=(), sin=()) -> "FourierSeries":
        """Build from a mean and per-harmonic cosine and sine coefficient lists."""
        cos, sin = list(cos), list(sin)
        a = max(len(cos), len(sin))
        cos += [0.0] * (a - len(cos))
        sin += [0.0] * (a - len(sin))
        c = [mean] + [v for pair in zip(cos, sin) for v in pair]
        return cls(c)

    @property
    def n_harmonics(self) -> int:
        return (self.coeffs.shape[0] - 1) // 2

    @property
    def mean(self) -> Float[Array, ""]:
        return self.coeffs[0]

    def __call__(self, phase, derivative: int = 0):
        """Value (or `derivative`-th derivative in φ) at `phase`."""
        return series_value(self.coeffs, phase, derivative)

    def normalised(self) -> "FourierSeries":
        """The series divided by its mean (the seed's normalisation, eq 3.19ff)."""
        return FourierSeries(self.coeffs / self.coeffs[0])

    def scaled(self, factor) -> "FourierSeries":
        return FourierSeries(self.coeffs * factor)

    def padded(self, n_harmonics: int) -> "FourierSeries":
        """The same series with zero coefficients up to `n_harmonics`."""
        extra = n_coeffs(n_harmonics) - self.coeffs.shape[0]
        if extra < 0:
            raise ValueError(f"cannot pad {self.n_harmonics} harmonics down to {n_harmonics}")
        return FourierSeries(jnp.concatenate([self.coeffs, jnp.zeros(extra)]))


def fit_samples(values, n_harmonics: int) -> FourierSeries:
    """Least-squares Fourier fit of `values` sampled uniformly over one period (φ = 2πj/n)."""
    values = np.asarray(values, float)
    n = values.shape[0]
    if n < n_coeffs(n_harmonics):
        raise ValueError(
            f"`fit_samples(n_harmonics={n_harmonics})` needs at least {n_coeffs(n_harmonics)} samples; got {n}."
        )
    phase = 2 * np.pi * np.arange(n) / n
    e = basis(phase, n_harmonics)
    c, *_ = np.linalg.lstsq(e, values, rcond=None)
    return FourierSeries(c)


def state_at(hb, coeffs, omega, t=0.0):
    """The state ``[q, q']`` at time `t` of a periodic solution given by harmonic coefficients.

    **Arguments:**

    - `hb`: the discretisation the coefficients belong to (any object with `n_harmonics` and
      `fundamental(omega)`, e.g. [`hypoidjax.HarmonicBalance`][]).
    - `coeffs`: full coefficients ``(2R+1, ndof)`` in the layout above, harmonics of the
      fundamental ``w = hb.fundamental(omega)`` (``Ω/ν``).
    - `omega`: excitation frequency Ω.
    - `t`: time (scalar or array of any shape); ``t = 0`` is excitation phase 0.

    **Returns:** ``[q(t), q'(t)]``, shape ``(*t.shape, 2 ndof)``, with ``q' = w dq/dφ``.
    """
    c = jnp.asarray(coeffs, float)
    w = hb.fundamental(omega)
    e = basis(w * jnp.asarray(t, float), hb.n_harmonics)
    d = jnp.asarray(derivative_matrix(hb.n_harmonics))
    return jnp.concatenate([e @ c, w * (e @ (d @ c))], axis=-1)
