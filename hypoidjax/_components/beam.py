"""Straight 3-D Timoshenko beam elements and a 1-D beam assembly (shafts, propeller shafts).

**Local frame and DOF order.** The beam axis is local **z**. Each node has six DOFs in the
order ``[ux, uy, uz, θx, θy, θz]``; global matrices are node-major, DOF ``6*node + dof``.

- axial: ``uz`` (``EA``); torsion: ``θz`` (``GJ``);
- bending in the **x-z plane**: ``ux`` with ``θy``, and ``dux/dz = +θy`` for a slender beam
  (a rotation ``θy`` about +y turns the +z axis towards +x), resisted by `Iy`, the second
  moment of area about the local y axis;
- bending in the **y-z plane**: ``uy`` with ``θx``, and ``duy/dz = -θx`` (a rotation about +x
  turns +z towards -y), resisted by `Iz`. The name `Iz` is kept from the familiar
  ``(A, Iy, Iz, J)`` section tuple of beam-along-x codes: here it is the second moment that
  resists bending in the y-z plane (about the local x axis). For circular sections
  ``Iy = Iz``.

**Timoshenko shear.** Per bending plane ``Φ = 12 E I / (κ G A L²)``; the stiffness and the
consistent mass (translational plus rotary inertia) are the classical shear-deformable element
(Przemieniecki, *Theory of Matrix Structural Analysis*, 1968, §5.6 and §11.6).
``euler_bernoulli=True`` sets ``Φ = 0`` and, unless `rotary_inertia` is given, drops the
rotary inertia (the textbook Euler-Bernoulli beam whose ``β_n L`` values are tabulated).
Torsional inertia uses the polar second moment ``Iy + Iz`` (equal to `J` for circular
sections).
"""

from collections.abc import Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .._validation import check_array, check_finite, check_positive


_arr = lambda a: jnp.asarray(a, float)

STEEL = dict(E=210e9, nu=0.3, rho=7850.0)
"""Default material: steel, ``E = 210 GPa``, ``ν = 0.3``, ``ρ = 7850 kg/m³``."""

# Local DOF indices of the two bending planes, [u1, θ1, u2, θ2], and their sign conventions.
_XZ = np.array([0, 4, 6, 10])  # ux, θy : dux/dz = +θy
_YZ = np.array([1, 3, 7, 9])  # uy, θx : duy/dz = -θx
_YZ_SIGN = np.array([1.0, -1.0, 1.0, -1.0])
_AXIAL = np.array([2, 8])
_TORSION = np.array([5, 11])


class BeamSection(eqx.Module):
    """Cross-section properties (scalars, or arrays with one entry per element).

    - `area`: A [m²]. `Iy`: second moment for x-z bending [m⁴]. `Iz`: second moment for
      y-z bending [m⁴] (see the module docstring). `J`: torsion constant [m⁴].
    - `shear_factor`: Timoshenko shear coefficient κ [-].

    Unpacks as ``area, Iy, Iz, J, shear_factor = section``.
    """

    area: Float[Array, "..."] = eqx.field(converter=_arr)
    Iy: Float[Array, "..."] = eqx.field(converter=_arr)
    Iz: Float[Array, "..."] = eqx.field(converter=_arr)
    J: Float[Array, "..."] = eqx.field(converter=_arr)
    shear_factor: Float[Array, "..."] = eqx.field(converter=_arr)

    def __check_init__(self):
        for name in ("area", "Iy", "Iz", "J", "shear_factor"):
            check_positive("BeamSection", name, getattr(self, name))

    def __iter__(self):
        return iter((self.area, self.Iy, self.Iz, self.J, self.shear_factor))

    @property
    def polar(self):
        """Polar second moment ``Iy + Iz`` [m⁴] (torsional inertia per unit ρL)."""
        return self.Iy + self.Iz


def _cowper_tube(m, nu):
    """Cowper's (1966) shear coefficient of a hollow circle, ``m = r_inner / r_outer``."""
    m2 = (1 + m**2) ** 2
    return 6 * (1 + nu) * m2 / ((7 + 6 * nu) * m2 + (20 + 12 * nu) * m**2)


def tube_section(outer_radius, wall_thickness, nu=0.3) -> BeamSection:
    """Hollow circular section.

    **Arguments:** `outer_radius` r_o [m], `wall_thickness` t [m] (``0 < t <= r_o``), Poisson
    ratio `nu` (for the shear coefficient only).

    Shear coefficient: Cowper (1966), ``κ = 6(1+ν)(1+m²)² / ((7+6ν)(1+m²)² + (20+12ν)m²)``
    with ``m = r_i/r_o``; it tends to ``6(1+ν)/(7+6ν)`` (solid) and to
    ``2(1+ν)/(4+3ν) ≈ 0.53`` for a thin tube (ν = 0.3).
    """
    check_positive("tube_section", "outer_radius", outer_radius)
    check_positive("tube_section", "wall_thickness", wall_thickness)
    ro, t = _arr(outer_radius), _arr(wall_thickness)
    check_array("tube_section", "wall_thickness", t - ro, lambda a: a <= 0, "a thickness <= outer_radius")
    ri = ro - t
    area = jnp.pi * (ro**2 - ri**2)
    i = jnp.pi * (ro**4 - ri**4) / 4
    return BeamSection(area, i, i, 2 * i, _cowper_tube(ri / ro, nu))


def solid_section(radius, nu=0.3) -> BeamSection:
    """Solid circular section of `radius` [m]; ``κ = 6(1+ν)/(7+6ν)`` (Cowper, 0.886 at ν=0.3)."""
    check_positive("solid_section", "radius", radius)
    r = _arr(radius)
    i = jnp.pi * r**4 / 4
    return BeamSection(jnp.pi * r**2, i, i, 2 * i, _cowper_tube(jnp.zeros_like(r), nu))


def _bending_k(EI, L, phi):
    """4x4 bending stiffness for ``[u1, θ1, u2, θ2]`` with ``du/dz = +θ``."""
    c = EI / ((1 + phi) * L**3)
    L2 = L * L
    return c * jnp.array(
        [
            [12, 6 * L, -12, 6 * L],
            [6 * L, (4 + phi) * L2, -6 * L, (2 - phi) * L2],
            [-12, -6 * L, 12, -6 * L],
            [6 * L, (2 - phi) * L2, -6 * L, (4 + phi) * L2],
        ]
    )


def _bending_m(rhoA, rhoI, L, phi, rotary):
    """4x4 consistent mass (translational + rotary inertia) for ``[u1, θ1, u2, θ2]``."""
    p, p2, L2 = phi, phi * phi, L * L
    a = 13 / 35 + 7 * p / 10 + p2 / 3
    b = (11 / 210 + 11 * p / 120 + p2 / 24) * L
    c = 9 / 70 + 3 * p / 10 + p2 / 6
    d = (13 / 420 + 3 * p / 40 + p2 / 24) * L
    e = (1 / 105 + p / 60 + p2 / 120) * L2
    f = (1 / 140 + p / 60 + p2 / 120) * L2
    mt = rhoA * L / (1 + p) ** 2 * jnp.array([[a, b, c, -d], [b, e, d, -f], [c, d, a, -b], [-d, -f, -b, e]])
    g = 6 / 5
    h = (1 / 10 - p / 2) * L
    i = (2 / 15 + p / 6 + p2 / 3) * L2
    j = (-1 / 30 - p / 6 + p2 / 6) * L2
    mr = rhoI / ((1 + p) ** 2 * L) * jnp.array([[g, h, -g, h], [h, i, -h, j], [-g, -h, g, -h], [h, j, -h, i]])
    return mt + (mr if rotary else 0.0)


def timoshenko_beam_element(
    length,
    E,
    G,
    rho,
    area,
    Iy,
    Iz,
    J,
    shear_factor,
    *,
    euler_bernoulli: bool = False,
    rotary_inertia: bool | None = None,
):
    """Stiffness and consistent mass of a 2-node 3-D beam element along local z.

    **Arguments:** `length` L [m]; `E`, `G` [Pa]; `rho` [kg/m³]; `area` [m²]; `Iy` (x-z
    bending), `Iz` (y-z bending), `J` (torsion) [m⁴]; `shear_factor` κ [-].
    `euler_bernoulli`: ``Φ = 0``. `rotary_inertia`: include the rotary inertia of the
    cross-section (default: ``not euler_bernoulli``).

    **Returns:** ``(K, M)``, each 12x12, DOFs ``[ux, uy, uz, θx, θy, θz]`` of node 1 then 2
    (module docstring: sign conventions). Traceable in every physical argument.
    """
    rotary = (not euler_bernoulli) if rotary_inertia is None else bool(rotary_inertia)
    L = _arr(length)
    ip = Iy + Iz

    def phi(i):
        return 0.0 * L if euler_bernoulli else 12 * E * i / (shear_factor * G * area * L**2)

    K = jnp.zeros((12, 12))
    M = jnp.zeros((12, 12))
    kxz, mxz = _bending_k(E * Iy, L, phi(Iy)), _bending_m(rho * area, rho * Iy, L, phi(Iy), rotary)
    s = jnp.asarray(_YZ_SIGN)
    kyz = s[:, None] * _bending_k(E * Iz, L, phi(Iz)) * s[None, :]
    myz = s[:, None] * _bending_m(rho * area, rho * Iz, L, phi(Iz), rotary) * s[None, :]
    two = jnp.array([[1.0, -1.0], [-1.0, 1.0]])
    two_m = jnp.array([[2.0, 1.0], [1.0, 2.0]]) / 6
    for idx, k, m in (
        (_XZ, kxz, mxz),
        (_YZ, kyz, myz),
        (_AXIAL, E * area / L * two, rho * area * L * two_m),
        (_TORSION, G * J / L * two, rho * ip * L * two_m),
    ):
        K = K.at[np.ix_(idx, idx)].add(k)
        M = M.at[np.ix_(idx, idx)].add(m)
    return K, M


def reduce_dofs(K, M=None, fixed_dofs: Sequence[int] = ()):
    """Remove the `fixed_dofs` (clamped to zero) from square matrices.

    **Returns:** ``(K_r, M_r, kept)`` where `kept` is the NumPy index array of the retained
    global DOFs (``K_r = K[kept][:, kept]``); ``M_r`` is ``None`` when `M` is.
    """
    n = K.shape[0]
    fixed = np.unique(np.asarray(list(fixed_dofs), int))
    if fixed.size and (fixed.min() < 0 or fixed.max() >= n):
        raise ValueError(f"`reduce_dofs(fixed_dofs=...)` got {fixed.tolist()}; expected DOF indices in [0, {n}).")
    kept = np.setdiff1d(np.arange(n), fixed)
    ix = np.ix_(kept, kept)
    return K[ix], (None if M is None else M[ix]), kept


def generalised_eigh(K, M):
    """Eigenvalues and M-normalised eigenvectors of ``K φ = ω² M φ`` (M positive definite)."""
    Lc = jnp.linalg.cholesky(M)
    A = jax.scipy.linalg.solve_triangular(Lc, K, lower=True)
    A = jax.scipy.linalg.solve_triangular(Lc, A.T, lower=True)
    w2, y = jnp.linalg.eigh(0.5 * (A + A.T))
    phi = jax.scipy.linalg.solve_triangular(Lc.T, y, lower=False)
    return w2, phi


class BeamModel(eqx.Module):
    """A straight beam along z discretised into 2-node Timoshenko elements (6 DOF per node).

    **Arguments:**

    - `nodes`: node positions along the axis [m], strictly increasing (element lengths > 0).
    - `section`: a [`BeamSection`][] with scalar entries (uniform) or one entry per element
      (stepped shafts).
    - `E` [Pa], `nu` [-], `rho` [kg/m³]: material, steel by default; ``G = E / (2(1+ν))``.
    - `euler_bernoulli`, `rotary_inertia`: passed to [`timoshenko_beam_element`][] (static).

    Global DOF ``6*node + dof`` with ``dof`` in ``[ux, uy, uz, θx, θy, θz]``.
    """

    nodes: Float[Array, " nnode"] = eqx.field(converter=_arr)
    section: BeamSection
    E: Float[Array, ""] = eqx.field(converter=_arr, default=STEEL["E"])
    nu: Float[Array, ""] = eqx.field(converter=_arr, default=STEEL["nu"])
    rho: Float[Array, ""] = eqx.field(converter=_arr, default=STEEL["rho"])
    euler_bernoulli: bool = eqx.field(static=True, default=False)
    rotary_inertia: bool | None = eqx.field(static=True, default=None)

    def __check_init__(self):
        w = "BeamModel"
        if self.nodes.ndim != 1 or self.nodes.shape[0] < 2:
            raise ValueError(f"`{w}(nodes=...)` got shape {self.nodes.shape}; expected a 1-D array of >= 2 positions.")
        check_finite(w, "nodes", self.nodes)
        check_array(
            w,
            "nodes (element lengths)",
            jnp.diff(self.nodes),
            lambda a: a > 0,
            "strictly increasing positions (element lengths > 0)",
        )
        ne = self.n_elements
        for name, v in zip(("area", "Iy", "Iz", "J", "shear_factor"), self.section):
            if v.ndim not in (0, 1) or (v.ndim == 1 and v.shape[0] != ne):
                raise ValueError(f"`{w}(section.{name}=...)` got shape {v.shape}; expected a scalar or ({ne},).")
        check_positive(w, "E", self.E)
        check_positive(w, "rho", self.rho)
        check_array(w, "nu", self.nu, lambda a: (a > -1) & (a < 0.5), "a Poisson ratio in (-1, 0.5)")

    @property
    def n_nodes(self) -> int:
        return self.nodes.shape[0]

    @property
    def n_elements(self) -> int:
        return self.nodes.shape[0] - 1

    @property
    def ndof(self) -> int:
        return 6 * self.n_nodes

    @property
    def G(self):
        return self.E / (2 * (1 + self.nu))

    @property
    def lengths(self):
        return jnp.diff(self.nodes)

    def element_matrices(self):
        """Per-element ``(K_e, M_e)``, each ``(n_elements, 12, 12)``."""
        ne = self.n_elements
        props = [jnp.broadcast_to(v, (ne,)) for v in self.section]

        def one(L, a, iy, iz, j, kap):
            return timoshenko_beam_element(
                L,
                self.E,
                self.G,
                self.rho,
                a,
                iy,
                iz,
                j,
                kap,
                euler_bernoulli=self.euler_bernoulli,
                rotary_inertia=self.rotary_inertia,
            )

        return jax.vmap(one)(self.lengths, *props)

    def assemble(self):
        """Global ``(K, M)``, ``6 n_nodes`` square, node-major."""
        ke, me = self.element_matrices()
        idx = 6 * np.arange(self.n_elements)[:, None] + np.arange(12)[None, :]
        rows = np.broadcast_to(idx[:, :, None], ke.shape)
        cols = np.broadcast_to(idx[:, None, :], ke.shape)
        n = self.ndof
        K = jnp.zeros((n, n)).at[rows, cols].add(ke)
        M = jnp.zeros((n, n)).at[rows, cols].add(me)
        return K, M

    def dof(self, node: int, dof: int) -> int:
        """Global index of local `dof` (0..5) at `node`; a node that does not exist is refused."""
        if not (0 <= int(node) < self.n_nodes):
            raise ValueError(f"`BeamModel.dof(node=...)` got {node}; expected a node index in [0, {self.n_nodes}).")
        if not (0 <= int(dof) < 6):
            raise ValueError(f"`BeamModel.dof(dof=...)` got {dof}; expected 0..5.")
        return 6 * int(node) + int(dof)

    def node_dofs(self, node: int) -> np.ndarray:
        """The six global DOFs of `node`."""
        return np.array([self.dof(node, d) for d in range(6)])

    def reduced(self, fixed_dofs: Sequence[int] = ()):
        """``(K_r, M_r, kept)`` with the `fixed_dofs` clamped (see [`reduce_dofs`][])."""
        K, M = self.assemble()
        return reduce_dofs(K, M, fixed_dofs)

    def static_deflection(self, loads, fixed_dofs: Sequence[int]):
        """Global displacement vector under the global load vector `loads` [N, N m]."""
        Kr, _, kept = self.reduced(fixed_dofs)
        x = jnp.linalg.solve(Kr, jnp.asarray(loads, float)[kept])
        return jnp.zeros(self.ndof).at[kept].set(x)

    def natural_frequencies(self, fixed_dofs: Sequence[int] = (), n_modes: int | None = None):
        """Undamped natural frequencies [rad/s], ascending (rigid-body modes ≈ 0).

        Negative round-off eigenvalues of rigid-body modes are clipped to 0.
        """
        Kr, Mr, _ = self.reduced(fixed_dofs)
        w2, _ = generalised_eigh(Kr, Mr)
        w = jnp.sqrt(jnp.clip(w2, 0.0))
        return w if n_modes is None else w[:n_modes]


def uniform_beam(length, section: BeamSection, n_elements: int, **material) -> BeamModel:
    """A uniform beam of `length` [m] split into `n_elements` equal elements."""
    if int(n_elements) < 1:
        raise ValueError(f"`uniform_beam(n_elements=...)` got {n_elements}; expected an integer >= 1.")
    check_positive("uniform_beam", "length", length)
    return BeamModel(jnp.linspace(0.0, length, int(n_elements) + 1), section, **material)
