"""The gearbox housing as a reduced linear substructure (sections 6.3-6.5).

- Rigid-body interpolation (eqs 6.18-6.21): the six rigid-body DOFs of a bearing location from
  the translations of three or more nearby measured points, by least squares, and the modified
  mode shapes ``[Φm]`` that replace those points by the rigid-body coordinates.
- [`hypoidjax.HousingSubstructure`][]: mass, damping and stiffness of a chosen set of modes
  (modal ``I, diag(2ζω), diag(ω²)``; physical ``Φ⁻ᵀ(·)Φ⁻¹`` when the shapes are square), the
  state-space ``A, B`` of eqs 6.22-6.23.
- Coupling: direct (eq 6.24: the bearing springs join the rotor's and the housing's
  coordinates) and partial-mode condensation ``x2 = Φm q`` (eqs 6.25-6.26).
- The analytical 10-DOF housing of Table 6.2 with a spatial map to 14 points × 3 directions,
  the synthetic "measurement" of section 6.5.1.

All matrices are jax arrays: the substructure and the couplings are differentiable in the
modal parameters.
"""

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .._validation import check_nonnegative, check_positive
from .modal_id import ModalModel


_arr = lambda a: jnp.asarray(a, float)


def _bad(where: str, name: str, value, expected: str) -> ValueError:
    return ValueError(f"`{where}({name}=...)` got {value}; expected {expected}.")


# Rigid-body interpolation.


def _skew(r):
    x, y, z = r[..., 0], r[..., 1], r[..., 2]
    o = jnp.zeros_like(x)
    return jnp.stack([jnp.stack([o, -z, y], -1), jnp.stack([z, o, -x], -1), jnp.stack([-y, x, o], -1)], -2)


def rigid_body_matrix(points, reference) -> Float[Array, "3n 6"]:
    """Rows ``[I₃, -[r_i]×]`` of eq 6.21: translations of `points` from a small rigid motion.

    A rigid motion ``(u_p, θ)`` of the body at `reference` moves point i (offset
    ``r_i = x_i - x_p``) by ``u_i = u_p + θ × r_i = u_p - [r_i]× θ``; e.g. the x row is
    ``[1, 0, 0, 0, Z_i, -Y_i]`` as in eq 6.21.

    **Arguments:** `points` ``(n, 3)`` [m], `reference` ``(3,)`` [m].
    **Returns:** ``(3n, 6)``, DOFs ``[ux, uy, uz, θx, θy, θz]`` of the reference point.
    """
    r = _arr(points) - _arr(reference)
    if r.ndim != 2 or r.shape[1] != 3:
        raise _bad("rigid_body_matrix", "points", f"shape {np.shape(points)}", "(n, 3) positions [m]")
    eye = jnp.broadcast_to(jnp.eye(3), (r.shape[0], 3, 3))
    return jnp.concatenate([eye, -_skew(r)], axis=2).reshape(3 * r.shape[0], 6)


def rigid_body_interpolation(points, reference) -> Float[Array, "6 3n"]:
    """Least-squares map from the translations of `points` to six rigid-body DOFs (eq 6.21).

    Needs at least three non-collinear points (the ``3n × 6`` matrix must have rank 6).
    **Returns:** ``G⁺`` ``(6, 3n)`` so that ``[u_p, θ] = G⁺ [u_1; u_2; ...]``.
    """
    G = rigid_body_matrix(points, reference)
    n = G.shape[0] // 3
    if n < 3 or np.linalg.matrix_rank(np.asarray(G), tol=1e-9 * float(jnp.abs(G).max())) < 6:
        raise _bad(
            "rigid_body_interpolation",
            "points",
            f"{n} point(s) of rank {np.linalg.matrix_rank(np.asarray(G))}",
            "at least three non-collinear points",
        )
    return jnp.linalg.pinv(G)


def modified_mode_shapes(shapes, groups, keep_dofs=None) -> Float[Array, "n_new n_modes"]:
    """Modified mode shapes ``[Φm]``: measured points replaced by rigid-body coordinates.

    **Arguments:**

    - `shapes`: mode shapes at the measured DOFs ``(n_meas, n_modes)``.
    - `groups`: list of ``(rows, points, reference)``: `rows` are the ``3n`` measured DOF
      indices (x, y, z of each point in turn), `points` ``(n, 3)`` their positions, `reference`
      the bearing location; each group contributes six rows ``[ux, uy, uz, θx, θy, θz]``.
    - `keep_dofs`: measured DOFs to keep as they are (default: every one not in a group).

    **Returns:** ``[Φm]`` with the kept measured rows first, then six rows per group.
    """
    shapes = _arr(shapes)
    n = shapes.shape[0]
    used = set()
    blocks = []
    for rows, points, reference in groups:
        rows = np.asarray(rows, int)
        if rows.size != 3 * np.shape(points)[0] or rows.min() < 0 or rows.max() >= n:
            raise _bad("modified_mode_shapes", "groups", rows.tolist(), f"3 DOF indices in [0, {n}) per point")
        used |= set(rows.tolist())
        blocks.append(rigid_body_interpolation(points, reference) @ shapes[rows])
    keep = [i for i in range(n) if i not in used] if keep_dofs is None else list(keep_dofs)
    return jnp.concatenate([shapes[jnp.asarray(keep, int)]] + blocks, axis=0) if keep else jnp.concatenate(blocks, 0)


# Substructure.


class HousingSubstructure(eqx.Module):
    """A housing (or any linear structure) held as `n_modes` real normal modes at its DOFs.

    **Arguments:**

    - `omega`: natural frequencies [rad/s], > 0. `zeta`: modal damping ratios [-], ≥ 0.
    - `shapes`: mass-normalised mode shapes ``Φm`` at the housing DOFs that are coupled or
      observed ``(n_dof, n_modes)`` (e.g. the rigid-body coordinates at the bearings from
      [`hypoidjax.modified_mode_shapes`][]).

    Build one from an identified [`hypoidjax.ModalModel`][] with `from_modal`.
    """

    omega: Float[Array, " n_modes"] = eqx.field(converter=_arr)
    zeta: Float[Array, " n_modes"] = eqx.field(converter=_arr)
    shapes: Float[Array, "n_dof n_modes"] = eqx.field(converter=_arr)

    def __check_init__(self):
        w = "HousingSubstructure"
        check_positive(w, "omega", self.omega)
        check_nonnegative(w, "zeta", self.zeta)
        if self.omega.ndim != 1 or self.zeta.shape != self.omega.shape:
            raise _bad(w, "zeta", self.zeta.shape, f"shape {self.omega.shape} like omega")
        if self.shapes.ndim != 2 or self.shapes.shape[1] != self.omega.shape[0]:
            raise _bad(w, "shapes", self.shapes.shape, f"(n_dof, {self.omega.shape[0]})")

    @classmethod
    def from_modal(cls, model: ModalModel, n_modes: int | None = None, shapes=None):
        """The first `n_modes` modes of `model`, optionally with modified `shapes` (``Φm``)."""
        n = model.n_modes if n_modes is None else int(n_modes)
        if not 1 <= n <= model.n_modes:
            raise _bad("HousingSubstructure.from_modal", "n_modes", n_modes, f"an integer in [1, {model.n_modes}]")
        phi = model.shapes if shapes is None else _arr(shapes)
        return cls(model.omega[:n], model.zeta[:n], phi[:, :n])

    @property
    def n_modes(self) -> int:
        return self.omega.shape[0]

    def truncate(self, n_modes: int) -> "HousingSubstructure":
        """The first `n_modes` modes (the partial set of eqs 6.25-6.26)."""
        if not 1 <= int(n_modes) <= self.n_modes:
            raise _bad("HousingSubstructure.truncate", "n_modes", n_modes, f"an integer in [1, {self.n_modes}]")
        n = int(n_modes)
        return HousingSubstructure(self.omega[:n], self.zeta[:n], self.shapes[:, :n])

    @property
    def n_dof(self) -> int:
        return self.shapes.shape[0]

    def modal_matrices(self):
        """``(M_r, C_r, K_r) = (I, diag(2ζω), diag(ω²))`` in modal coordinates q."""
        return jnp.eye(self.n_modes), jnp.diag(2 * self.zeta * self.omega), jnp.diag(self.omega**2)

    def physical_matrices(self):
        """``(M, C, K) = Φ⁻ᵀ (I, diag(2ζω), diag(ω²)) Φ⁻¹`` at the housing DOFs.

        Defined only when there are as many modes as DOFs (otherwise the physical model is not
        definite; use [`hypoidjax.couple_modal`][], eqs 6.25-6.26).
        """
        if self.n_modes != self.n_dof:
            raise _bad(
                "HousingSubstructure.physical_matrices",
                "shapes",
                f"{self.n_dof} DOFs x {self.n_modes} modes",
                "as many modes as DOFs (square shapes); use couple_modal otherwise",
            )
        P = jnp.linalg.inv(self.shapes)
        return tuple(P.T @ m @ P for m in self.modal_matrices())

    def state_space(self):
        """``(A, B)`` of ``A y' + B y = [0; f]``, ``y = [x'; x]`` (eqs 6.22-6.23).

        ``A = [[0, M], [M, C]]``, ``B = [[-M, 0], [0, K]]`` with the physical matrices (the text
        prints the ``-M`` block without its sign). Requires square shapes.
        """
        M, C, K = self.physical_matrices()
        Z = jnp.zeros_like(M)
        return jnp.block([[Z, M], [M, C]]), jnp.block([[-M, Z], [Z, K]])

    def frf(self, freqs_hz, outputs=None, inputs=None):
        """Receptance at the housing DOFs [m/N] (rows `outputs`, columns `inputs`; default all)."""
        w = 2 * jnp.pi * jnp.asarray(freqs_hz, float)
        den = self.omega**2 - w[:, None] ** 2 + 2j * self.zeta * self.omega * w[:, None]
        po = self.shapes if outputs is None else self.shapes[jnp.asarray(outputs, int)]
        pi = self.shapes if inputs is None else self.shapes[jnp.asarray(inputs, int)]
        return jnp.einsum("or,kr,ir->koi", po, 1 / den, pi)


# Coupling.


def _link(n1, n2, dofs1, dofs2, k_link, where, names=("dofs1", "dofs2")):
    """Incidence ``D`` (m × (n1+n2)) with ``D x = x1[dofs1] - x2[dofs2]``."""
    dofs1, dofs2 = np.asarray(dofs1, int), np.asarray(dofs2, int)
    if dofs1.shape != dofs2.shape or dofs1.ndim != 1:
        raise _bad(where, names[1], dofs2.tolist(), f"as many DOFs as {names[0]} ({dofs1.size})")
    for name, d, n in ((names[0], dofs1, n1), (names[1], dofs2, n2)):
        if d.size and (d.min() < 0 or d.max() >= n):
            raise _bad(where, name, d.tolist(), f"DOF indices in [0, {n})")
    m = dofs1.size
    k = _arr(k_link)
    if k.shape != (m, m):
        raise _bad(where, "k_link", f"shape {k.shape}", f"({m}, {m})")
    D = np.zeros((m, n1 + n2))
    D[np.arange(m), dofs1] = 1.0
    D[np.arange(m), n1 + dofs2] = -1.0
    return jnp.asarray(D)


def _blockdiag(a, b):
    return jnp.block([[a, jnp.zeros((a.shape[0], b.shape[1]))], [jnp.zeros((b.shape[0], a.shape[1])), b]])


def couple_direct(sys1, sys2, dofs1, dofs2, k_link, c_link):
    """Direct coupling of two linear systems through link springs and dampers (eq 6.24).

    **Arguments:**

    - `sys1`, `sys2`: ``(M, C, K)`` of the two systems (e.g. geared rotor, housing) without
      the link; `dofs1`, `dofs2`: the coupled coordinates (``x1,coup``, ``x2,coup``).
    - `k_link`, `c_link`: link stiffness [N/m] and damping [N s/m] matrices (m × m, e.g. the
      bearing stiffness ``K1,coup``), acting on ``x1,coup - x2,coup``.

    **Returns:** ``(M, C, K)`` in ``[x1; x2]``: the link adds ``Dᵀ K_link D`` with
    ``D x = x1,coup - x2,coup``, which is the block pattern of eq 6.24.
    """
    n1, n2 = sys1[0].shape[0], sys2[0].shape[0]
    D = _link(n1, n2, dofs1, dofs2, k_link, "couple_direct")
    M = _blockdiag(_arr(sys1[0]), _arr(sys2[0]))
    C = _blockdiag(_arr(sys1[1]), _arr(sys2[1])) + D.T @ _arr(c_link) @ D
    K = _blockdiag(_arr(sys1[2]), _arr(sys2[2])) + D.T @ _arr(k_link) @ D
    return M, C, K


def couple_modal(sys1, dofs1, housing: HousingSubstructure, housing_dofs, k_link, c_link):
    """Partial-mode coupling: ``x2 = Φm q`` (eqs 6.25-6.26).

    The housing enters through its modal matrices only; the coupled coordinates become
    ``[x1; q]`` (semi-physical and modal). With ``T = blockdiag(I, Φm)`` the result equals
    ``Tᵀ (direct coupling) T`` for any number of modes, exactly.

    **Arguments:** `sys1` ``(M, C, K)``; `dofs1` coupled DOFs of system 1; `housing`;
    `housing_dofs` rows of ``housing.shapes`` joined to `dofs1`; `k_link`, `c_link` as in
    [`hypoidjax.couple_direct`][].

    **Returns:** ``(M, C, K)`` of size ``n1 + n_modes``.
    """
    n1 = sys1[0].shape[0]
    D = _link(n1, housing.n_dof, dofs1, housing_dofs, k_link, "couple_modal", ("dofs1", "housing_dofs"))
    T = _blockdiag(jnp.eye(n1), housing.shapes)
    Dq = D @ T
    Mr, Cr, Kr = housing.modal_matrices()
    M = _blockdiag(_arr(sys1[0]), Mr)
    C = _blockdiag(_arr(sys1[1]), Cr) + Dq.T @ _arr(c_link) @ Dq
    K = _blockdiag(_arr(sys1[2]), Kr) + Dq.T @ _arr(k_link) @ Dq
    return M, C, K


def coupling_transform(n1: int, housing: HousingSubstructure):
    """``T = blockdiag(I_n1, Φm)`` of eq 6.25: ``[x1; x2] = T [x1; q]``."""
    return _blockdiag(jnp.eye(n1), housing.shapes)


# Table 6.2: the analytical 10-DOF housing and its synthetic measurement.


def table_6_2_matrices(coupling_stiffness=0.0, coupling_damping=0.0):
    """``(M, C, K)`` of the Table 6.2 housing: ten unit masses, ``K_i = 2.25e6 i²`` N/m,
    ``C_i = 150 i`` N s/m (i = 1..10).

    The text does not state the topology; here each spring-damper grounds its own mass (ten
    oscillators, ``ω_i = 1500 i`` rad/s = 238.7 i Hz, each with ζ = 5 %: the table's numbers
    are exactly these, which a chain would not give). Optional weak springs/dampers
    `coupling_stiffness`, `coupling_damping` join neighbours ``i, i+1`` (0: none, the default).
    Coordinates 1-5 are the pinion bearing's five non-spin DOFs, 6-10 the gear bearing's.
    """
    i = np.arange(1, 11)
    K = np.diag(2.25e6 * i**2.0)
    C = np.diag(150.0 * i)
    L = np.zeros((10, 10))
    for a in range(9):
        L[a : a + 2, a : a + 2] += np.array([[1.0, -1.0], [-1.0, 1.0]])
    L[4:6, 4:6] -= np.array([[1.0, -1.0], [-1.0, 1.0]])  # pinion and gear groups joined only via ground
    return (
        jnp.eye(10),
        jnp.asarray(C) + coupling_damping * jnp.asarray(L),
        jnp.asarray(K) + coupling_stiffness * jnp.asarray(L),
    )


#: Bearing locations of the synthetic housing [m] (housing frame; pinion axis y, gear axis x).
PINION_BEARING = np.array([0.0, -0.15, 0.0])
GEAR_BEARING = np.array([0.18, 0.05, -0.03])
#: The 14 measured points [m]: 1-4 on the pinion bearing boss, 5-8 on the gear bearing boss,
#: 9-14 on the housing walls.
MEASURED_POINTS = np.array(
    [
        [0.05, -0.15, 0.0],
        [-0.05, -0.15, 0.0],
        [0.0, -0.15, 0.05],
        [0.0, -0.10, -0.05],
        [0.18, 0.10, -0.03],
        [0.18, 0.0, -0.03],
        [0.18, 0.05, 0.02],
        [0.13, 0.05, -0.08],
        [0.10, -0.20, 0.12],
        [-0.12, 0.05, 0.10],
        [0.25, -0.10, -0.10],
        [0.05, 0.20, 0.12],
        [-0.10, -0.05, -0.15],
        [0.30, 0.15, 0.08],
    ]
)
PINION_DOFS = (0, 1, 2, 3, 5)  # [ux, uy, uz, θx, θz]: spin θy excluded
GEAR_DOFS = (0, 1, 2, 4, 5)  # [ux, uy, uz, θy, θz]: spin θx excluded
#: Excited (point, direction): points 9 (y), 11 (x) and 13 (z), the choice of three wall
#: points that excites the weakest of the ten modes best (every mode ≥ 0.32 of its largest
#: mapped amplitude in at least one input).
EXCITATIONS = ((8, 1), (10, 0), (12, 2))


#: Length that turns the rotational housing coordinates into displacements: coordinate ``ℓθ``.
ROTATION_LENGTH = 0.1


def table_6_2_spatial_map(length_scale: float = 0.3, rotation_length: float = ROTATION_LENGTH):
    """``T`` (42 × 10): the 14 points' 3 translations from the ten housing coordinates.

    Each group (pinion: coordinates 1-5, gear: 6-10) is the rigid motion of its bearing boss
    (the five non-spin DOFs of eq 6.21, spin zero). The ten coordinates are unit masses, so
    the rotational ones are taken as ``ℓ_r θ`` [m] with ℓ_r = `rotation_length` (a 1 kg mass at
    radius ℓ_r): the rotations ``θ = q/ℓ_r`` are then as visible in the FRFs as the
    translations. Points on a boss follow it rigidly (weight 1); wall points follow each boss
    with weight ``exp(-(d/ℓ)²)``, d the distance to that bearing, ℓ = `length_scale` [m].
    Rigid-body interpolation of points 1-4 (5-8) thus recovers the pinion (gear) coordinates
    exactly (rotations as θ, i.e. the coordinate over ℓ_r).
    """
    T = np.zeros((42, 10))
    for k, p in enumerate(MEASURED_POINTS):
        for g, (ref, dofs) in enumerate(((PINION_BEARING, PINION_DOFS), (GEAR_BEARING, GEAR_DOFS))):
            on_boss = k < 4 if g == 0 else 4 <= k < 8
            if k < 8:
                wgt = 1.0 if on_boss else 0.0
            else:
                wgt = np.exp(-((np.linalg.norm(p - ref) / length_scale) ** 2))
            G = np.asarray(rigid_body_matrix(p[None], ref))
            scale = np.where(np.asarray(dofs) >= 3, 1 / rotation_length, 1.0)
            T[3 * k : 3 * k + 3, 5 * g : 5 * g + 5] = wgt * G[:, list(dofs)] * scale
    return T


def table_6_2_example(coupling_stiffness=0.0):
    """The synthetic measurement: ``(M, C, K, T, input_rows)``; `input_rows` index T's rows."""
    M, C, K = table_6_2_matrices(coupling_stiffness)
    T = table_6_2_spatial_map()
    return M, C, K, T, tuple(3 * p + d for p, d in EXCITATIONS)


def bearing_groups():
    """Rigid-body interpolation groups ``(rows, points, reference)`` of the two bearings."""
    out = []
    for pts, ref in ((range(0, 4), PINION_BEARING), (range(4, 8), GEAR_BEARING)):
        pts = list(pts)
        rows = [3 * p + d for p in pts for d in range(3)]
        out.append((rows, MEASURED_POINTS[pts], ref))
    return out
