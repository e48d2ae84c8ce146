"""The system interface: the one seam between physics and solvers.

A system is an `eqx.Module` with a constant mass matrix and a pure generalised-force function

$$M \\ddot q = F(t, q, \\dot q; \\Omega),$$

where Ω is the excitation (mesh) frequency, passed as an argument so that one compiled solver
serves every frequency. Harmonic balance, continuation, Floquet and time integration see only
this interface, never a concrete system.
"""

import abc

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Float

from ._custom_types import DOFVector


class AbstractSystem(eqx.Module):
    """Base class of every dynamical system hypoidjax solves.

    Subclasses implement `ndof`, `mass_matrix` and `force`; `period`, `reference_state` and
    `vector_field` have sensible defaults.
    """

    @property
    @abc.abstractmethod
    def ndof(self) -> int:
        """Number of degrees of freedom (static)."""

    @abc.abstractmethod
    def mass_matrix(self) -> Float[Array, "ndof ndof"]:
        """Constant mass matrix ``M`` (``ndof x ndof``)."""

    @abc.abstractmethod
    def force(self, t, q: DOFVector, v: DOFVector, omega) -> DOFVector:
        """Generalised force ``F(t, q, q'; Ω)`` so that ``M q'' = F``. Pure and traceable."""

    def period(self, omega):
        """Excitation period ``2π/Ω`` (in the system's time unit)."""
        return 2 * jnp.pi / omega

    def reference_state(self) -> DOFVector:
        """A state near the operating point (e.g. the static deflection): start guesses."""
        return jnp.zeros(self.ndof)

    def switch_functions(self, q):
        """Scalar functions of q whose zeros are where the force kinks or jumps (default none).

        Floquet splits its steps at their crossings and applies saltation matrices there.
        """
        return jnp.zeros((0,))

    def variational_model(self) -> "AbstractSystem":
        """The system whose variational equation Floquet uses (default: itself)."""
        return self

    def vector_field(self, t, y, omega):
        """First-order form ``y = [q, q']``, ``y' = [q', M⁻¹ F]`` (diffrax's signature)."""
        n = self.ndof
        q, v = y[:n], y[n:]
        a = jnp.linalg.solve(self.mass_matrix(), self.force(t, q, v, omega))
        return jnp.concatenate([v, a])


class LinearSystem(AbstractSystem):
    """``M q'' + C q' + K q = f_c cos(Ω t) + f_s sin(Ω t) + f_0`` (any number of DOFs).

    A reference system with a closed-form frequency response, used to test every solver.
    """

    M: Float[Array, "ndof ndof"] = eqx.field(converter=lambda a: jnp.asarray(a, float))
    C: Float[Array, "ndof ndof"] = eqx.field(converter=lambda a: jnp.asarray(a, float))
    K: Float[Array, "ndof ndof"] = eqx.field(converter=lambda a: jnp.asarray(a, float))
    f_cos: Float[Array, " ndof"] = eqx.field(converter=lambda a: jnp.asarray(a, float))
    f_sin: Float[Array, " ndof"] = eqx.field(converter=lambda a: jnp.asarray(a, float))
    f_mean: Float[Array, " ndof"] = eqx.field(converter=lambda a: jnp.asarray(a, float))

    def __check_init__(self):
        n = self.M.shape[0]
        for name in ("M", "C", "K"):
            if getattr(self, name).shape != (n, n):
                raise ValueError(f"`LinearSystem({name}=...)` must be {n}x{n}")
        for name in ("f_cos", "f_sin", "f_mean"):
            if getattr(self, name).shape != (n,):
                raise ValueError(f"`LinearSystem({name}=...)` must have shape ({n},)")

    @property
    def ndof(self) -> int:
        return self.M.shape[0]

    def mass_matrix(self):
        return self.M

    def force(self, t, q, v, omega):
        return self.f_cos * jnp.cos(omega * t) + self.f_sin * jnp.sin(omega * t) + self.f_mean - self.C @ v - self.K @ q

    def receptance(self, omega):
        """Complex amplitude of the response to ``f_cos - i f_sin`` (closed form)."""
        h = -(omega**2) * self.M + 1j * omega * self.C + self.K
        return jnp.linalg.solve(h, self.f_cos - 1j * self.f_sin)


class Duffing(AbstractSystem):
    """``μ x'' + c x' + κ x + γ x³ = P cos(Ω t)``: the classic hardening oscillator."""

    mu: Float[Array, ""] = eqx.field(converter=lambda a: jnp.asarray(a, float), default=1.0)
    c: Float[Array, ""] = eqx.field(converter=lambda a: jnp.asarray(a, float), default=0.05)
    kappa: Float[Array, ""] = eqx.field(converter=lambda a: jnp.asarray(a, float), default=1.0)
    gamma: Float[Array, ""] = eqx.field(converter=lambda a: jnp.asarray(a, float), default=0.1)
    P: Float[Array, ""] = eqx.field(converter=lambda a: jnp.asarray(a, float), default=0.18)

    @property
    def ndof(self) -> int:
        return 1

    def mass_matrix(self):
        return self.mu.reshape(1, 1)

    def force(self, t, q, v, omega):
        x = q[0]
        return jnp.stack([self.P * jnp.cos(omega * t) - self.c * v[0] - self.kappa * x - self.gamma * x**3])


class Mathieu(AbstractSystem):
    """``x'' + (δ + ε cos(Ω t)) x = 0``: parametric stability reference (Floquet tests)."""

    delta: Float[Array, ""] = eqx.field(converter=lambda a: jnp.asarray(a, float), default=0.0)
    epsilon: Float[Array, ""] = eqx.field(converter=lambda a: jnp.asarray(a, float), default=0.1)

    @property
    def ndof(self) -> int:
        return 1

    def mass_matrix(self):
        return jnp.ones((1, 1))

    def force(self, t, q, v, omega):
        return -(self.delta + self.epsilon * jnp.cos(omega * t)) * q
