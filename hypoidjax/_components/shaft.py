"""Shaft-bearing assemblies and their condensed support stiffness (eq 5.6, Figs 5.3, 5.5, 6.7).

A shaft is a [`BeamModel`][] along its local z axis; each rolling-element bearing adds its
5x5 stiffness (embedded in 6x6 with a zero spin row and column) at its node, grounded to a
rigid housing. The **support stiffness** at the body's reference node is obtained two ways:

- eq 5.6: apply the unit loads at the reference node, solve for the displacement vectors
  ``d_i`` there and invert ``[d_1 ... d_6]``;
- static (Guyan) condensation onto the reference node, ``K_mm - K_ms K_ss⁻¹ K_sm``.

They are equal (tested). **The spin DOF is free**, as in the text: no bearing resists θz, so
the model has a rigid spin mode and eq 5.6's sixth unit load (a torque about the axis) has no
static solution. A straight beam's torsion is decoupled from its bending and axial DOFs and
the bearings have zero spin stiffness, so every θz DOF is removed exactly before solving (a
tested fact, not an approximation) and the 5x5 result is embedded in a 6x6 matrix with a
zero spin row and column (what the 14-DOF model expects, equations.md §2).
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .. import _linalg
from .._validation import check_finite
from .beam import BeamModel, reduce_dofs, solid_section
from .bearing import TABLE_5_1_BEARINGS, RollingBearing, table_bearing


_arr = lambda a: jnp.asarray(a, float)
SPIN = 5


class ShaftBearingAssembly(eqx.Module):
    """A shaft on rolling-element bearings with a reference node (the gear body's attachment).

    **Arguments:**

    - `shaft`: the [`BeamModel`][] (axis z).
    - `bearings`: tuple of [`RollingBearing`][]s.
    - `bearing_nodes`: node index of each bearing (static).
    - `reference_node`: node where the gear body sits (static).
    - `bearing_displacements`: ``(n_bearings, 5)`` operating-point displacements [m, rad] at
      which each bearing's stiffness is taken (see [`ShaftBearingAssembly.at_preload`][]).
    """

    shaft: BeamModel
    bearings: tuple[RollingBearing, ...]
    bearing_nodes: tuple[int, ...] = eqx.field(static=True)
    reference_node: int = eqx.field(static=True)
    bearing_displacements: Float[Array, "nb 5"] = eqx.field(converter=_arr)

    def __check_init__(self):
        w = "ShaftBearingAssembly"
        n = self.shaft.n_nodes
        if not (isinstance(self.reference_node, (int, np.integer)) and 0 <= self.reference_node < n):
            raise ValueError(
                f"`{w}(reference_node=...)` got {self.reference_node!r}; expected a node index in [0, {n})."
            )
        if len(self.bearing_nodes) != len(self.bearings) or len(self.bearings) < 1:
            raise ValueError(
                f"`{w}(bearing_nodes=...)` got {self.bearing_nodes!r}; expected one node per bearing "
                f"({len(self.bearings)} bearings)."
            )
        for b in self.bearing_nodes:
            if not (isinstance(b, (int, np.integer)) and 0 <= b < n):
                raise ValueError(f"`{w}(bearing_nodes=...)` got {b!r}; expected node indices in [0, {n}).")
        if self.bearing_displacements.shape != (len(self.bearings), 5):
            raise ValueError(
                f"`{w}(bearing_displacements=...)` got shape {self.bearing_displacements.shape}; "
                f"expected ({len(self.bearings)}, 5)."
            )
        check_finite(w, "bearing_displacements", self.bearing_displacements)

    @classmethod
    def at_preload(
        cls, shaft, bearings, bearing_nodes, reference_node, axial_loads, radial_loads=None
    ) -> "ShaftBearingAssembly":
        """Assembly with each bearing at its own operating point (axial preload, radial load, no tilt)."""
        radial_loads = [0.0] * len(bearings) if radial_loads is None else radial_loads
        d = jnp.stack([b.operating_point(fa, fr)[0] for b, fa, fr in zip(bearings, axial_loads, radial_loads)])
        return cls(shaft, tuple(bearings), tuple(int(i) for i in bearing_nodes), int(reference_node), d)

    @property
    def n_bearings(self) -> int:
        return len(self.bearings)

    def cage_angles(self, shaft_angle):
        """Cage angle of each bearing after the shaft has turned `shaft_angle` [rad] (eq 5.9)."""
        return jnp.stack([b.cage_speed_ratio() * shaft_angle for b in self.bearings])

    def bearing_matrices(self, cage_angles=None):
        """``(n_bearings, 6, 6)`` bearing stiffnesses at the given cage angles [rad] (default 0)."""
        ca = jnp.zeros(self.n_bearings) if cage_angles is None else jnp.asarray(cage_angles, float)
        return jnp.stack([b.stiffness_6x6(d, c) for b, d, c in zip(self.bearings, self.bearing_displacements, ca)])

    def stiffness(self, cage_angles=None, bearing_matrices=None):
        """Global stiffness of shaft plus bearings (6 DOF per node).

        `bearing_matrices` ``(n_bearings, 6, 6)`` overrides the bearings' own matrices.
        """
        K, _ = self.shaft.assemble()
        kbs = self.bearing_matrices(cage_angles) if bearing_matrices is None else bearing_matrices
        for node, kb in zip(self.bearing_nodes, kbs):
            i = self.shaft.node_dofs(node)
            K = K.at[np.ix_(i, i)].add(kb)
        return K

    def _spin_free(self, K):
        spin = [6 * n + SPIN for n in range(self.shaft.n_nodes)]
        Kr, _, kept = reduce_dofs(K, None, spin)
        ref = self.shaft.node_dofs(self.reference_node)[:5]
        master = np.searchsorted(kept, ref)
        return Kr, master

    def support_stiffness(self, cage_angles=None, method: str = "unit_loads", bearing_matrices=None):
        """6x6 support stiffness at the reference node [N/m, N, N m/rad], zero spin row/column.

        `method`: ``"unit_loads"`` (eq 5.6: ``[d_1 ... d_5]⁻¹``) or ``"guyan"`` (static
        condensation). Both act on the model with its spin DOFs removed (module docstring).
        """
        Kr, master = self._spin_free(self.stiffness(cage_angles, bearing_matrices))
        if method == "unit_loads":
            loads = jnp.zeros((Kr.shape[0], 5)).at[master, np.arange(5)].set(1.0)
            d = _linalg.solve(Kr, loads)[master, :]
            k5 = _linalg.inv(d)
        elif method == "guyan":
            slave = np.setdiff1d(np.arange(Kr.shape[0]), master)
            kmm = Kr[np.ix_(master, master)]
            kms = Kr[np.ix_(master, slave)]
            kss = Kr[np.ix_(slave, slave)]
            k5 = kmm - kms @ _linalg.solve(kss, kms.T)
        else:
            raise ValueError(f"`support_stiffness(method=...)` got {method!r}; expected 'unit_loads' or 'guyan'.")
        k5 = 0.5 * (k5 + k5.T)
        return jnp.zeros((6, 6)).at[:5, :5].set(k5)

    def support_over_pass(self, n_samples: int = 21, bearing: int = 0):
        """Shaft angles over one roller pass of bearing `bearing` and the 6x6 support matrix at each."""
        b = self.bearings[bearing]
        period = 2 * np.pi / (b.n_elements * float(b.cage_speed_ratio()))
        phi = jnp.linspace(0.0, period, n_samples)
        return phi, _over_pass(self, phi)


@eqx.filter_jit
def _over_pass(assembly, phi):
    return jax.vmap(lambda p: assembly.support_stiffness(assembly.cage_angles(p)))(phi)


LAYOUTS = {
    # (span reference → first bearing, span first → second bearing) [m], bearing numbers
    ("pinion", "5.1"): ((0.014, 0.130), (1, 2)),
    ("gear", "5.1"): ((0.019, 0.180), (3, 4)),
    ("pinion", "6.1"): ((0.030, 0.100), (1, 2)),
    ("gear", "6.1"): ((0.015, 0.050), (3, 4)),
}
"""Figs 5.5 (Table 5.1) and 6.7 / 7.5 (Tables 6.1, 7.2): the reference point overhangs the
bearing pair; spans are read as consecutive (reference → near bearing → far bearing)."""

DEFAULT_SHAFT_DIAMETER = {"pinion": 0.05, "gear": 0.06}
"""Not given by the text: a plausible solid steel shaft, 50 mm (pinion) and 60 mm (gear)."""


def shaft_assembly_example(
    body: str = "pinion",
    table: str = "5.1",
    *,
    diameter=None,
    elements_per_span: int = 4,
    length_factor=1.0,
    radial_to_axial=0.0,
    **material,
) -> ShaftBearingAssembly:
    """The pinion or gear shaft-bearing assembly of Fig 5.5 (``table="5.1"``) or 6.7 (``"6.1"``).

    Node 0 is the reference point; the near bearing carries +z thrust, the far one is mounted
    the other way round (a preloaded opposed pair). Each bearing is at its Table 5.1 axial
    load with a radial load ``radial_to_axial × axial`` (default 0, the ISO/TS 16281
    axial-only case), ISO/TS 16281 constant times `length_factor` on the roller length.
    `diameter` [m] defaults to `DEFAULT_SHAFT_DIAMETER`.
    """
    t = "6.1" if table in ("6.1", "7.2") else table
    if (body, t) not in LAYOUTS:
        raise ValueError(
            f"`shaft_assembly_example(body=..., table=...)` got {(body, table)!r}; "
            "expected body 'pinion' or 'gear' and table '5.1', '6.1' or '7.2'."
        )
    if int(elements_per_span) < 1:
        raise ValueError(f"`shaft_assembly_example(elements_per_span=...)` got {elements_per_span!r}; expected >= 1.")
    (s1, s2), numbers = LAYOUTS[(body, t)]
    m = int(elements_per_span)
    nodes = np.concatenate([np.linspace(0, s1, m + 1), s1 + np.linspace(0, s2, m + 1)[1:]])
    dia = DEFAULT_SHAFT_DIAMETER[body] if diameter is None else diameter
    shaft = BeamModel(nodes, solid_section(0.5 * _arr(dia)), **material)
    bearings = [
        table_bearing(numbers[0], table, orientation=1, length_factor=length_factor),
        table_bearing(numbers[1], table, orientation=-1, length_factor=length_factor),
    ]
    fa = [TABLE_5_1_BEARINGS[n]["axial_load"] for n in numbers]
    fr = [radial_to_axial * f for f in fa]
    return ShaftBearingAssembly.at_preload(shaft, bearings, (m, 2 * m), 0, fa, fr)
