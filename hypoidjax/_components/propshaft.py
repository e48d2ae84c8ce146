"""The propeller shaft of chapter 7: a stepped thin-walled tube (Table 7.1), its bending modes,
its Craig-Bampton reduction at the pinion end and the universal-joint coupling (eq 7.15).

**Geometry and frames.** The shaft is a [`hypoidjax.BeamModel`][] (the shared beam element of
``beam.py``) along its local z axis from the far end (node 0, section 1) to the end joined to
the pinion (last node, section 2). Only bending enters: the shaft's torsion is the driveline's
spring ``kE`` and its axial motion is not coupled, so the model keeps the four bending DOFs per
node ``[ux, uy, θx, θy]`` (the two planes decouple in a straight beam).

In the pinion frame (the pinion spins about its y axis; the propeller shaft lies along its
negative y axis, Fig 7.4) the shaft's local axes are ``x_loc = x_p``, ``y_loc = -z_p``,
``z_loc = y_p`` (from the far end towards the pinion): see [`hypoidjax.PINION_FROM_SHAFT`][].

**Radius reading.** Table 7.1 gives a "radius" and a wall thickness without saying which radius;
`radius_reading="outer"` takes it as the outer radius, ``"mean"`` as the mid-wall radius (outer
radius ``r + t/2``). Material: steel (``E = 210 GPa``, ``ν = 0.3``, ``ρ = 7850 kg/m³``) unless
configured.
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .._validation import check_int, check_nonnegative, check_positive
from .beam import STEEL, BeamModel, BeamSection, generalised_eigh, reduce_dofs, tube_section
from .craig_bampton import CraigBamptonModel, craig_bampton


_arr = lambda a: jnp.asarray(a, float)

#: Bending DOFs kept per node (indices into ``[ux, uy, uz, θx, θy, θz]``).
BENDING_DOFS = (0, 1, 3, 4)
#: Columns: the shaft's local axes in the pinion frame.
PINION_FROM_SHAFT = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
BOUNDARY_CONDITIONS = ("free-free", "pinned-pinned", "pinned-free", "fixed-free", "fixed-pinned")
TABLE_7_1 = dict(lengths=(0.4, 0.8), radii=(0.025, 0.03095), thicknesses=(0.0016, 0.0016))
TEXT_FIFTH_BENDING_HZ = 3455.0


def _end_dofs(kind: str, node: int) -> list[int]:
    """Local bending DOF slots fixed at one end: pinned fixes ux, uy; fixed also θx, θy."""
    if kind == "free":
        return []
    if kind == "pinned":
        return [4 * node + 0, 4 * node + 1]
    if kind == "fixed":
        return [4 * node + k for k in range(4)]
    raise ValueError(f"end condition {kind!r}; expected 'free', 'pinned' or 'fixed'.")


class Propshaft(eqx.Module):
    """Stepped tubular propeller shaft (Table 7.1 by default).

    **Arguments:**

    - `lengths`, `radii`, `thicknesses`: per section [m], > 0 (wall thickness below the
      outer radius).
    - `E` [Pa], `nu` [-], `rho` [kg/m³]: material (steel by default).
    - `radius_reading`: ``"outer"`` or ``"mean"`` (static; module docstring).
    - `euler_bernoulli`: Euler-Bernoulli (no shear, no rotary inertia) instead of Timoshenko.
    - `elements_per_section`: FE mesh (static).
    """

    lengths: Float[Array, " n_sec"] = eqx.field(converter=_arr)
    radii: Float[Array, " n_sec"] = eqx.field(converter=_arr)
    thicknesses: Float[Array, " n_sec"] = eqx.field(converter=_arr)
    E: Float[Array, ""] = eqx.field(converter=_arr, default=STEEL["E"])
    nu: Float[Array, ""] = eqx.field(converter=_arr, default=STEEL["nu"])
    rho: Float[Array, ""] = eqx.field(converter=_arr, default=STEEL["rho"])
    radius_reading: str = eqx.field(static=True, default="outer")
    euler_bernoulli: bool = eqx.field(static=True, default=False)
    elements_per_section: int = eqx.field(static=True, default=24)

    def __check_init__(self):
        w = "Propshaft"
        n = self.lengths.shape
        if self.lengths.ndim != 1 or n[0] < 1:
            raise ValueError(f"`{w}(lengths=...)` got shape {n}; expected a 1-D array of section lengths.")
        for name in ("radii", "thicknesses"):
            if getattr(self, name).shape != n:
                raise ValueError(f"`{w}({name}=...)` got shape {getattr(self, name).shape}; expected {n} like lengths.")
        for name in ("lengths", "radii", "thicknesses", "E", "rho"):
            check_positive(w, name, getattr(self, name))
        if self.radius_reading not in ("outer", "mean"):
            raise ValueError(f"`{w}(radius_reading=...)` got {self.radius_reading!r}; expected 'outer' or 'mean'.")
        check_int(w, "elements_per_section", self.elements_per_section, 1)
        # tube_section checks 0 < t <= r_outer with the field named.
        self.section()

    def outer_radii(self):
        """Outer radius of each section [m] under the chosen reading."""
        return self.radii if self.radius_reading == "outer" else self.radii + self.thicknesses / 2

    def section(self) -> BeamSection:
        """Per-element tube section (Cowper shear coefficient)."""
        rep = lambda a: jnp.repeat(a, self.elements_per_section)
        return tube_section(rep(self.outer_radii()), rep(self.thicknesses), self.nu)

    def beam(self) -> BeamModel:
        ne = self.elements_per_section
        nodes = [jnp.zeros(1)]
        start = 0.0
        for k in range(self.lengths.shape[0]):
            nodes.append(start + self.lengths[k] * jnp.arange(1, ne + 1) / ne)
            start = start + self.lengths[k]
        return BeamModel(jnp.concatenate(nodes), self.section(), self.E, self.nu, self.rho, self.euler_bernoulli)

    @property
    def n_nodes(self) -> int:
        return self.lengths.shape[0] * self.elements_per_section + 1

    @property
    def length(self):
        return jnp.sum(self.lengths)

    def bending_matrices(self):
        """``(K, M)`` on the bending DOFs ``[ux, uy, θx, θy]`` of every node (``4 node + k``)."""
        K, M = self.beam().assemble()
        keep = (6 * np.arange(self.n_nodes)[:, None] + np.asarray(BENDING_DOFS)[None]).ravel()
        ix = np.ix_(keep, keep)
        return K[ix], M[ix]

    def interface_dofs(self) -> tuple[int, ...]:
        """Bending DOFs ``[ux, uy, θx, θy]`` of the pinion end (the last node)."""
        last = self.n_nodes - 1
        return tuple(4 * last + k for k in range(4))

    def boundary_dofs(self, boundary: str) -> list[int]:
        """Fixed bending DOFs for ``"A-B"`` (A: far end, node 0; B: pinion end), e.g.
        ``"pinned-free"``; each of ``free``, ``pinned`` (ux = uy = 0) or ``fixed``."""
        parts = boundary.split("-")
        if len(parts) != 2:
            raise ValueError(f"`Propshaft.boundary_dofs(boundary=...)` got {boundary!r}; expected e.g. 'pinned-free'.")
        try:
            return _end_dofs(parts[0], 0) + _end_dofs(parts[1], self.n_nodes - 1)
        except ValueError as e:
            raise ValueError(f"`Propshaft.boundary_dofs(boundary=...)` got {boundary!r}: {e}") from None

    def bending_frequencies(self, boundary: str = "free-free", n_modes: int = 5, plane: str = "xz"):
        """The first `n_modes` elastic bending natural frequencies [Hz] in one plane.

        The two planes are identical for a round tube; `plane` ``"xz"`` uses ``ux, θy``,
        ``"yz"`` ``uy, θx``. Rigid-body modes (free or pinned ends) are dropped: their count is
        known from the boundary condition (free-free 2, pinned-free 1, otherwise 0).
        """
        n_modes = check_int("Propshaft.bending_frequencies", "n_modes", n_modes, 1)
        K, M = self.bending_matrices()
        slots = (0, 3) if plane == "xz" else (1, 2)
        other = [4 * n + k for n in range(self.n_nodes) for k in range(4) if k not in slots]
        fixed = sorted(set(other) | set(self.boundary_dofs(boundary)))
        Kr, Mr, _ = reduce_dofs(K, M, fixed)
        w2, _ = generalised_eigh(Kr, Mr)
        rigid = {"free-free": 2, "pinned-free": 1, "free-pinned": 1}.get(boundary, 0)
        w = jnp.sqrt(jnp.clip(w2, 0.0))[rigid : rigid + n_modes]
        return w / (2 * jnp.pi)

    def craig_bampton(self, n_modes: int, zeta=None, far_end: str = "free") -> CraigBamptonModel:
        """Craig-Bampton reduction (eqs 7.1-7.4) with the fixed interface at the pinion end.

        Interface ``x_b = [ux, uy, θx, θy]`` of the last node (shaft frame; to the pinion frame
        with [`hypoidjax.shaft_interface_to_pinion`][]); `n_modes` fixed-interface modes with
        modal damping ratio(s) `zeta`; the far end ``"free"`` (the text's constraint-free
        shaft), ``"pinned"`` or ``"fixed"`` (those DOFs are removed first).
        """
        K, M = self.bending_matrices()
        fixed = _end_dofs(far_end, 0)
        Kr, Mr, kept = reduce_dofs(K, M, fixed)
        pos = {int(d): k for k, d in enumerate(kept)}
        return craig_bampton(Mr, Kr, [pos[d] for d in self.interface_dofs()], n_modes, zeta=zeta)


def table_7_1_propshaft(**kwargs) -> Propshaft:
    """The Table 7.1 shaft: 0.4 m of r = 0.025 m then 0.8 m of r = 0.03095 m, t = 1.6 mm."""
    return Propshaft(**{**TABLE_7_1, **kwargs})


def shaft_interface_to_pinion(xb):
    """Shaft interface ``[ux, uy, θx, θy]`` (shaft frame) → ``[x, z, θx, θz]`` (pinion frame).

    From [`hypoidjax.PINION_FROM_SHAFT`][]: ``x_p = ux``, ``z_p = -uy``, ``θx_p = θx``,
    ``θz_p = -θy``.
    """
    xb = _arr(xb)
    return jnp.stack([xb[..., 0], -xb[..., 1], xb[..., 2], -xb[..., 3]], axis=-1)


class UniversalJoint(eqx.Module):
    """Universal joint between the propeller shaft and the pinion (eqs 7.15-7.16).

    Translational springs and dampers along the pinion's x and z axes join the shaft's
    interface point to the point of the pinion shaft at distance `L` from the pinion's mass
    centre along -y (the joint). No moment is transferred directly; the joint forces load the
    pinion with moments through the lever `L`.

    Geometry: the joint point is ``r_J = (0, -L, 0)`` in the pinion frame, so a small pinion
    motion ``(u, θ)`` moves it by ``u + θ × r_J``:

    $$x_J = x_p + L\\,\\theta_z, \\qquad z_J = z_p - L\\,\\theta_x,$$

    the joint forces on the pinion are ``F_x = k_x (x_s - x_J) + c_x (ẋ_s - ẋ_J)`` and likewise
    z (eq 7.15), and their moments about the mass centre ``r_J × F`` are
    ``M_x = -L F_z``, ``M_z = L F_x`` (eq 7.16); the shaft receives ``-F``.

    **Arguments:** `kx`, `kz` [N/m] ≥ 0; `cx`, `cz` [N s/m] ≥ 0; `L` [m] > 0.

    Coordinates of the 8-DOF element: ``[x_s, z_s, x_p, y_p, z_p, θpx, θpy, θpz]`` (shaft
    interface translations in the pinion frame, then the pinion's six).
    """

    kx: Float[Array, ""] = eqx.field(converter=_arr)
    kz: Float[Array, ""] = eqx.field(converter=_arr)
    cx: Float[Array, ""] = eqx.field(converter=_arr)
    cz: Float[Array, ""] = eqx.field(converter=_arr)
    L: Float[Array, ""] = eqx.field(converter=_arr)

    def __check_init__(self):
        w = "UniversalJoint"
        for name in ("kx", "kz", "cx", "cz"):
            check_nonnegative(w, name, getattr(self, name))
        check_positive(w, "L", self.L)

    def joint_point(self, q_pinion):
        """``(x_J, z_J)`` of the pinion-side joint point."""
        q = _arr(q_pinion)
        return jnp.stack([q[0] + self.L * q[5], q[2] - self.L * q[3]])

    def forces(self, u_shaft, q_pinion, v_shaft=None, v_pinion=None):
        """``(F_on_shaft (2,), Q_on_pinion (6,))``: joint forces and the pinion's generalised
        forces ``[F_x, 0, F_z, M_x, 0, M_z]`` (eqs 7.15-7.16)."""
        d = _arr(u_shaft) - self.joint_point(q_pinion)
        F = jnp.stack([self.kx, self.kz]) * d
        if v_shaft is not None:
            F = F + jnp.stack([self.cx, self.cz]) * (_arr(v_shaft) - self.joint_point(v_pinion))
        Q = jnp.stack([F[0], 0.0 * F[0], F[1], -self.L * F[1], 0.0 * F[0], self.L * F[0]])
        return -F, Q

    def potential(self, u_shaft, q_pinion):
        """Spring energy ``½ Σ k (x_s - x_J)²`` [J]."""
        d = _arr(u_shaft) - self.joint_point(q_pinion)
        return 0.5 * (self.kx * d[0] ** 2 + self.kz * d[1] ** 2)

    def matrices(self):
        """``(K, C)`` of the 8-DOF element: ``Q = -K x - C x'`` (symmetric, positive semi-definite)."""

        def f(x, rate):
            Fs, Qp = self.forces(x[:2], x[2:]) if not rate else self.forces(0 * x[:2], 0 * x[2:], x[:2], x[2:])
            return -jnp.concatenate([Fs, Qp])

        x0 = jnp.zeros(8)
        return jax.jacfwd(lambda x: f(x, False))(x0), jax.jacfwd(lambda x: f(x, True))(x0)
