"""Lumped components of a driveline: inertias, torsional shafts, rigid gear bodies, linear elements.

Each is an [`hypoidjax.AbstractComponent`][] in SI units on its own coordinates. A rigid
body's six coordinates are ``[x, y, z, θx, θy, θz]`` in its own frame and it **spins about its
local z axis** (as the mesh, beam and bearing models do); ``θz`` is the spin.
"""

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Float

from .._systems.assembly import AbstractComponent
from .._validation import check_finite, check_nonnegative, check_positive


_arr = lambda a: jnp.asarray(a, float)


class Inertia(AbstractComponent):
    """A rotational inertia on one coordinate (engine, load) with a constant applied torque.

    - `inertia`: I [kg m²] > 0.
    - `torque`: applied torque [N m] (positive along the coordinate).
    """

    inertia: Float[Array, ""] = eqx.field(converter=_arr)
    torque: Float[Array, ""] = eqx.field(converter=_arr, default=0.0)

    def __check_init__(self):
        check_positive("Inertia", "inertia", self.inertia)
        check_finite("Inertia", "torque", self.torque)

    @property
    def ndof_local(self) -> int:
        return 1

    def mass(self):
        return self.inertia.reshape(1, 1)

    def external_force(self, t, omega):
        del t, omega
        return self.torque.reshape(1)


class TorsionalShaft(AbstractComponent):
    """A torsional spring-damper between two spin coordinates ``[θa, θb]``.

    - `stiffness_value`: k [N m/rad] > 0; `damping_value`: c [N m s/rad] ≥ 0 (default 0).
    """

    stiffness_value: Float[Array, ""] = eqx.field(converter=_arr)
    damping_value: Float[Array, ""] = eqx.field(converter=_arr, default=0.0)

    def __check_init__(self):
        check_positive("TorsionalShaft", "stiffness_value", self.stiffness_value)
        check_nonnegative("TorsionalShaft", "damping_value", self.damping_value)

    @property
    def ndof_local(self) -> int:
        return 2

    def stiffness(self):
        return self.stiffness_value * jnp.array([[1.0, -1.0], [-1.0, 1.0]])

    def damping(self):
        return self.damping_value * jnp.array([[1.0, -1.0], [-1.0, 1.0]])


class RigidBody(AbstractComponent):
    """A rigid gear body: mass, bending (transverse) and spin inertia, spinning about local z.

    - `mass_value`: m [kg] > 0.
    - `bending_inertia`: I_x = I_y [kg m²] > 0 (about the transverse axes through the mass centre).
    - `spin_inertia`: I_z [kg m²] > 0.

    Coordinates ``[x, y, z, θx, θy, θz]``; mass matrix ``diag(m, m, m, I_x, I_y, I_z)`` (eq 5.12).
    """

    mass_value: Float[Array, ""] = eqx.field(converter=_arr)
    bending_inertia: Float[Array, ""] = eqx.field(converter=_arr)
    spin_inertia: Float[Array, ""] = eqx.field(converter=_arr)

    def __check_init__(self):
        for name in ("mass_value", "bending_inertia", "spin_inertia"):
            check_positive("RigidBody", name, getattr(self, name))

    @property
    def ndof_local(self) -> int:
        return 6

    def mass(self):
        m, ib, iz = self.mass_value, self.bending_inertia, self.spin_inertia
        return jnp.diag(jnp.stack([m, m, m, ib, ib, iz]))


class LinearElement(AbstractComponent):
    """Constant matrices on any set of coordinates (e.g. a damping model of the assembled structure).

    - `M`, `C`, `K`: ``(n, n)`` matrices; zero matrices are allowed.
    """

    M: Float[Array, "n n"] = eqx.field(converter=_arr)
    C: Float[Array, "n n"] = eqx.field(converter=_arr)
    K: Float[Array, "n n"] = eqx.field(converter=_arr)

    def __check_init__(self):
        n = self.M.shape[0] if self.M.ndim == 2 else -1
        for name in ("M", "C", "K"):
            v = getattr(self, name)
            if v.shape != (n, n):
                raise ValueError(
                    f"`LinearElement({name}=...)` got shape {v.shape}; expected a square ({n}, {n}) matrix."
                )
            check_finite("LinearElement", name, v)

    @property
    def ndof_local(self) -> int:
        return self.M.shape[0]

    def mass(self):
        return self.M

    def damping(self):
        return self.C

    def stiffness(self):
        return self.K
