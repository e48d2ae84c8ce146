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
from ._spectral import StructureSpectrum, structure_spectrum


class LinearStructure(eqx.Module):
    """The constant linear part of a system and the coordinates where the rest acts.

    A system exposing it promises, for every ``(t, q, q', Ω)``,

    $$F(t, q, \\dot q; \\Omega) = f_e(t; \\Omega) - C \\dot q - K q + B\\, g(t, B^T q, B^T \\dot q; \\Omega),$$

    with ``f_e`` = `system.external_force` (independent of the state), ``g`` =
    `system.reduced_force` (the nonlinear and time-varying rest, acting through the few columns
    of ``B``) and ``M`` = `system.mass_matrix()`. ``K`` includes any linear reference spring the
    system moves out of ``g`` (e.g. the mean mesh stiffness along the mean line of action), so
    that the dynamic stiffness ``K - (rω)² M + i rω C`` is invertible for every harmonic r ≥ 1
    and, on the complement of `rigid_modes`, for r = 0; ``C`` likewise any reference damper
    (the structured Floquet is exact for the linear part and collocates only ``g``'s Jacobian,
    so the smaller that Jacobian the more accurate its default steps).

    - `M`, `C`, `K`: ``(ndof, ndof)`` constant matrices.
    - `basis`: ``B``, ``(ndof, m)``; the condensed harmonic balance solves for the harmonics of
      the ``m`` coordinates ``z = Bᵀ q`` only.
    - `rigid_modes`: ``(ndof, k)`` null vectors of ``K`` (free rigid-body motions, e.g. the
      free rotation of a driveline between engine and load); ``k`` may be 0.
    - `spectrum`: ``None``, or the eigen-decomposition of the state matrix
      (`StructureSpectrum` of `hypoidjax._spectral`, set by `with_spectrum`, as a frozen
      system does): the condensed compliance and Floquet then need no solves or exponentials of
      ``ndof``-sized matrices per frequency.
    """

    M: Float[Array, "ndof ndof"]
    C: Float[Array, "ndof ndof"]
    K: Float[Array, "ndof ndof"]
    basis: Float[Array, "ndof m"]
    rigid_modes: Float[Array, "ndof k"]
    spectrum: StructureSpectrum | None = None

    def with_spectrum(self) -> "LinearStructure":
        """This structure with its `spectrum` computed (one eigen-decomposition)."""
        if self.spectrum is not None:
            return self
        spec = structure_spectrum(self.M, self.C, self.K, self.rigid_modes)
        return eqx.tree_at(lambda s: s.spectrum, self, spec, is_leaf=lambda x: x is None)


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

    def switch_functions(self, t, q, omega):
        """Scalar functions ``g(t, q; Ω)`` whose zeros are where the force kinks or jumps (default none).

        Floquet splits its steps at their crossings and applies saltation matrices there; the
        switching NI ends its steps on them. They must vanish exactly where the force changes
        branch: a contact that depends on the time (a transmission error) needs `t`.
        """
        del t, q, omega
        return jnp.zeros((0,))

    def jacobian_piecewise_constant(self) -> bool:
        """Whether ``∂F/∂q`` and ``∂F/∂q'`` are constant in time between the zeros of
        `switch_functions` (static; default False).

        True for a linear time-invariant system and for piecewise-linear forces with constant
        coefficients (a backlash with a constant mesh stiffness; a transmission error only
        forces the system and moves the switches). Floquet then propagates each interval
        between two switch crossings with one exact matrix exponential.
        """
        return False

    def rigid_modes(self) -> Float[Array, "ndof k"]:
        """Free rigid-body motions ``(ndof, k)`` (default none, k = 0).

        Along these the mean equation is singular and the solution is defined up to a
        constant: the harmonic balance fixes the gauge (zero mean along each mode) and Floquet
        leaves their neutral multipliers out of the stability test.
        """
        return jnp.zeros((self.ndof, 0))

    def excitation_periodic(self) -> bool:
        """Whether `force` is periodic with the excitation period ``2πν/Ω`` (default True).

        Harmonic balance needs it. A system with parts periodic at incommensurate frequencies
        (rolling-element bearings whose roller passes are not locked to the mesh) returns False;
        the harmonic-balance entry points then refuse it (integrate it in time, or average those
        parts first).
        """
        return True

    def structure(self) -> "LinearStructure | None":
        """The constant linear part and the nonlinear coordinates (default ``None``: none).

        Systems that return a [`hypoidjax.LinearStructure`][] also implement
        `external_force` and `reduced_force`; the condensed harmonic balance then works on
        the harmonics of ``Bᵀ q`` only. Systems without it use the full residual.
        """
        return None

    def has_structure(self) -> bool:
        """Whether `structure` returns one (override where that is cheaper than building it)."""
        return self.structure() is not None

    def external_force(self, t, omega) -> DOFVector:
        """State-independent excitation ``f_e(t; Ω)`` (only for systems with a `structure`)."""
        raise NotImplementedError(f"{type(self).__name__} has no linear structure")

    def reduced_force(self, t, z, zdot, omega):
        """Nonlinear/time-varying rest ``g(t, Bᵀq, Bᵀq'; Ω)`` of shape ``(m,)`` (with a `structure`)."""
        raise NotImplementedError(f"{type(self).__name__} has no linear structure")

    def frozen(self) -> "AbstractSystem":
        """The same system with its constant parts evaluated once (default: itself).

        Solvers call it at the top of their compiled functions, so that matrices assembled
        from the parameters (a condensed shaft-bearing support, the rigid modes) are computed
        once per call instead of in every iteration of their loops. The copy is a function of
        this system's leaves inside the trace, so derivatives flow through it there; it is not
        a substitute for this system as an input differentiated with respect to its parameters.
        """
        return self

    def variational_model(self) -> "AbstractSystem":
        """The system whose variational equation Floquet uses (default: itself)."""
        return self

    def vector_field(self, t, y, omega):
        """First-order form ``y = [q, q']``, ``y' = [q', M⁻¹ F]`` (diffrax's signature)."""
        n = self.ndof
        q, v = y[:n], y[n:]
        # M is constant: XLA hoists its inverse out of the integrators' loops, and each
        # evaluation is one matrix-vector product (17 % less time per step than a solve on the
        # 14-DOF rotor).
        a = jnp.linalg.inv(self.mass_matrix()) @ self.force(t, q, v, omega)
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

    def jacobian_piecewise_constant(self) -> bool:
        return True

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
