"""Shaft-bearing supports of a gear body as components (eq 5.6, section 5.2.4).

A support ties a rigid body's six coordinates ``[x, y, z, θx, θy, θz]`` (spin about local z)
to ground through the condensed stiffness of its [`hypoidjax.ShaftBearingAssembly`][]; the
spin row and column are zero (the bearings do not resist spin).

**Time-invariant** ([`Support`][]): the support matrix with every bearing's stiffness
averaged over its own roller pass, ``K̄_j`` (the orbit average the harmonic balance uses).

**Time-varying** ([`TimeVaryingSupport`][]): each bearing's rollers orbit at the cage speed
(eq 5.9) with the shaft speed ``ω_shaft = ω / N`` (ω the mesh frequency, N the body's tooth
count), so bearing j's stiffness ``K_j(t)`` is periodic in its cage angle ``κ_j ω t / N``
(κ_j the cage speed ratio) with the roller-pass period. The support matrix is the **exact**
condensation at every instant, made cheap by the Woodbury identity: the bearings change only
the few slave DOFs at their nodes (``U``), so with ``D(t) = blockdiag(K_j(t) - K̄_j)``,

$$K_s(t) = \\bar K_s + A\\, D (I + W D)^{-1} A^T,\\qquad A = K_{ms} G U,\\ W = U^T G U,\\
G = \\bar K_{ss}^{-1},$$

a ``5 n_b`` square solve per evaluation instead of the whole FE model (tested against the
full condensation). The bearings' own stiffness is Lim and Singh's, by autodiff, at the
instant's orbit angles (no fit: near a roller entering the load zone it has a ``δ^{1/9}``
cusp that a Fourier series resolves badly).

**Bearing reactions** ([`bearing_reactions`][]): the body's displacement imposed at the
reference node, the shaft-bearing FE model gives every bearing's displacement
``u_j = T_j q_body`` (static condensation, exact for the FE model); the bearing load is
``F_j = F_j(d_j⁰) + K_j u_j`` (operating-point load plus the linear increment with the
bearing's stiffness at that instant), reported as axial ``F_z``, radial ``|(F_x, F_y)|`` and
moment ``|(M_x, M_y)|``.
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .. import _linalg
from .._systems.assembly import AbstractComponent, AbstractReducedComponent, AbstractTimeVaryingComponent
from .._validation import check_finite, check_int
from .shaft import ShaftBearingAssembly


_arr = lambda a: jnp.asarray(a, float)


def condensation(asm: ShaftBearingAssembly, bearing_matrices):
    """Support matrix (6x6, zero spin) and bearing recovery matrices ``T`` ``(n_b, 5, 5)``.

    Static condensation of the spin-free shaft-bearing FE model on the reference node's five
    non-spin DOFs with the bearings' 6x6 matrices `bearing_matrices` ``(n_b, 6, 6)``;
    ``T_j`` maps the reference node's displacement to bearing j's node displacement.
    """
    nn = asm.shaft.n_nodes
    k = asm.stiffness(bearing_matrices=bearing_matrices)
    keep = np.array([6 * n + d for n in range(nn) for d in range(5)])
    kr = k[np.ix_(keep, keep)]
    master = 5 * asm.reference_node + np.arange(5)
    slave = np.setdiff1d(np.arange(5 * nn), master)
    kss = kr[np.ix_(slave, slave)]
    ksm = kr[np.ix_(slave, master)]
    us = -_linalg.solve(kss, ksm)
    s = jnp.zeros((5 * nn, 5)).at[master].set(jnp.eye(5)).at[slave].set(us)
    k5 = kr[np.ix_(master, master)] + ksm.T @ us
    k5 = 0.5 * (k5 + k5.T)
    t = jnp.stack([s[5 * n + np.arange(5)] for n in asm.bearing_nodes])
    return jnp.zeros((6, 6)).at[:5, :5].set(k5), t


def _pass_average(asm: ShaftBearingAssembly, n_samples: int):
    """Each bearing's 6x6 stiffness averaged over its roller pass, ``(n_b, 6, 6)``."""
    out = []
    for b, d in zip(asm.bearings, asm.bearing_displacements):
        c = 2 * jnp.pi / b.n_elements * jnp.arange(n_samples) / n_samples
        out.append(jnp.mean(jax.vmap(lambda ci: b.stiffness_6x6(d, ci))(c), axis=0))
    return jnp.stack(out)


def _operating_loads(asm: ShaftBearingAssembly):
    return jnp.stack([b.load(d) for b, d in zip(asm.bearings, asm.bearing_displacements)])


def _reaction_dict(numbers, f):
    out = {}
    for n, fj in zip(numbers, f):
        out[f"bearing{n}_axial"] = fj[2]
        out[f"bearing{n}_radial"] = jnp.sqrt(fj[0] ** 2 + fj[1] ** 2)
        out[f"bearing{n}_moment"] = jnp.sqrt(fj[3] ** 2 + fj[4] ** 2)
    return out


def bearing_reactions(recovery, bearing_matrices, operating_loads, q_body):
    """Bearing loads ``(n_b, 5)`` ``[Fx, Fy, Fz, Mx, My]`` [N, N m] for the body displacement `q_body` (6,)."""
    u = jnp.einsum("jab,b->ja", recovery, q_body[:5])
    return operating_loads + jnp.einsum("jab,jb->ja", bearing_matrices[:, :5, :5], u)


class Support(AbstractComponent):
    """Time-invariant support of one gear body (6 local coordinates, spin about z).

    - `matrix`: 6x6 support stiffness [N/m, N, N m/rad], zero spin row and column.
    - `recovery`: ``(n_b, 5, 5)`` body → bearing displacement maps; `bearing_matrices`
      ``(n_b, 6, 6)`` bearing stiffnesses; `operating_loads` ``(n_b, 5)`` bearing loads at the
      operating point (for the reactions).
    - `bearing_numbers`: the bearings' labels in the observables (static, e.g. ``(1, 2)``).
    - `damping_matrix`: 6x6 support damping (default zero).

    Build from a shaft-bearing assembly with [`support_from_assembly`][].
    """

    matrix: Float[Array, "6 6"] = eqx.field(converter=_arr)
    recovery: Float[Array, "nb 5 5"] = eqx.field(converter=_arr)
    bearing_matrices: Float[Array, "nb 6 6"] = eqx.field(converter=_arr)
    operating_loads: Float[Array, "nb 5"] = eqx.field(converter=_arr)
    bearing_numbers: tuple[int, ...] = eqx.field(static=True)
    damping_matrix: Float[Array, "6 6"] = eqx.field(converter=_arr, default=None)

    def __post_init__(self):
        if self.damping_matrix is None:
            self.damping_matrix = jnp.zeros((6, 6))

    def __check_init__(self):
        if self.matrix.shape != (6, 6):
            raise ValueError(f"`Support(matrix=...)` got shape {self.matrix.shape}; expected (6, 6).")
        nb = len(self.bearing_numbers)
        for name, shape in (
            ("recovery", (nb, 5, 5)),
            ("bearing_matrices", (nb, 6, 6)),
            ("operating_loads", (nb, 5)),
            ("damping_matrix", (6, 6)),
        ):
            if getattr(self, name).shape != shape:
                raise ValueError(f"`Support({name}=...)` got shape {getattr(self, name).shape}; expected {shape}.")
        check_finite("Support", "matrix", self.matrix)

    @property
    def ndof_local(self) -> int:
        return 6

    def stiffness(self):
        return self.matrix

    def damping(self):
        return self.damping_matrix

    def reactions(self, q):
        """Bearing loads ``(n_b, 5)`` at body displacement `q` (6,) [m, rad]."""
        return bearing_reactions(self.recovery, self.bearing_matrices, self.operating_loads, q)

    def observables(self, t, q, v, omega):
        del t, v, omega
        return _reaction_dict(self.bearing_numbers, self.reactions(q))


class TimeVaryingSupport(AbstractReducedComponent, AbstractTimeVaryingComponent):
    """Support whose bearings follow the roller orbit (eq 5.9); see the module docstring.

    - `mean`: 6x6 support matrix with pass-averaged bearings ``K̄_s`` (in `stiffness()`).
    - `coupling`: ``A`` ``(5, 5 n_b)``; `flexibility`: ``W`` ``(5 n_b, 5 n_b)`` (Woodbury terms).
    - `assembly`: the [`hypoidjax.ShaftBearingAssembly`][] (bearings, operating points).
    - `shaft_speed_ratio`: ``1/N``: shaft speed per mesh frequency.
    - `recovery`, `bearing_matrices`, `operating_loads`, `bearing_numbers`, `damping_matrix`:
      as for [`Support`][] (pass-averaged values; `time_invariant()` returns that support).

    The time-varying rest ``-(K_s(t) - K̄_s) q`` acts through the five non-spin coordinates.
    """

    mean: Float[Array, "6 6"] = eqx.field(converter=_arr)
    coupling: Float[Array, "5 m"] = eqx.field(converter=_arr)
    flexibility: Float[Array, "m m"] = eqx.field(converter=_arr)
    assembly: ShaftBearingAssembly
    shaft_speed_ratio: Float[Array, ""] = eqx.field(converter=_arr)
    recovery: Float[Array, "nb 5 5"] = eqx.field(converter=_arr)
    bearing_matrices: Float[Array, "nb 6 6"] = eqx.field(converter=_arr)
    operating_loads: Float[Array, "nb 5"] = eqx.field(converter=_arr)
    bearing_numbers: tuple[int, ...] = eqx.field(static=True)
    damping_matrix: Float[Array, "6 6"] = eqx.field(converter=_arr)

    @property
    def ndof_local(self) -> int:
        return 6

    def stiffness(self):
        return self.mean

    def damping(self):
        return self.damping_matrix

    def basis(self):
        return jnp.eye(6)[:, :5]

    def cage_angles(self, t, omega):
        """Cage angle of each bearing [rad] at time `t` [s] and mesh frequency `omega` [rad/s] (eq 5.9)."""
        return self.assembly.cage_angles(self.shaft_speed_ratio * omega * t)

    def _update(self, t, omega):
        kb = self.assembly.bearing_matrices(self.cage_angles(t, omega))[:, :5, :5]
        d = jax.scipy.linalg.block_diag(*(kb - self.bearing_matrices[:, :5, :5]))
        return kb, d, jnp.eye(d.shape[0]) + self.flexibility @ d

    def variation_at(self, t, omega):
        """``K_s(t) - K̄_s`` on the five non-spin coordinates (5x5), exact."""
        _, d, iwd = self._update(t, omega)
        dk = self.coupling @ d @ _linalg.solve(iwd, self.coupling.T)
        return 0.5 * (dk + dk.T)

    def matrix_at(self, t, omega):
        """The 6x6 support matrix at time `t`."""
        return self.mean.at[:5, :5].add(self.variation_at(t, omega))

    def reduced_force(self, t, z, zdot, omega):
        del zdot
        return -self.variation_at(t, omega) @ z

    def time_invariant(self) -> Support:
        return Support(
            self.mean,
            self.recovery,
            self.bearing_matrices,
            self.operating_loads,
            self.bearing_numbers,
            self.damping_matrix,
        )

    def reactions(self, t, q, omega):
        """Bearing loads ``(n_b, 5)`` at time `t` with every bearing at its orbit position (exact)."""
        kb, _, iwd = self._update(t, omega)
        u = -_linalg.solve(iwd, self.coupling.T @ q[:5]).reshape(-1, 5)
        return self.operating_loads + jnp.einsum("jab,jb->ja", kb, u)

    def observables(self, t, q, v, omega):
        del v
        return _reaction_dict(self.bearing_numbers, self.reactions(t, q, omega))


def _woodbury_terms(asm: ShaftBearingAssembly, bearing_matrices):
    """``A = K_ms G U`` and ``W = Uᵀ G U`` of the spin-free model with the given bearings."""
    nn = asm.shaft.n_nodes
    k = asm.stiffness(bearing_matrices=bearing_matrices)
    keep = np.array([6 * n + d for n in range(nn) for d in range(5)])
    kr = k[np.ix_(keep, keep)]
    master = 5 * asm.reference_node + np.arange(5)
    slave = np.setdiff1d(np.arange(5 * nn), master)
    pos = {int(g): i for i, g in enumerate(slave)}
    u_rows = [pos[5 * n + d] for n in asm.bearing_nodes for d in range(5)]
    u = jnp.zeros((slave.size, len(u_rows))).at[np.array(u_rows), np.arange(len(u_rows))].set(1.0)
    gu = _linalg.solve(kr[np.ix_(slave, slave)], u)
    return kr[np.ix_(master, slave)] @ gu, u.T @ gu


def support_from_assembly(
    asm: ShaftBearingAssembly,
    bearing_numbers=None,
    *,
    time_varying: bool = False,
    n_teeth: int = 1,
    n_samples: int = 32,
    damping_matrix=None,
):
    """A [`Support`][] (or [`TimeVaryingSupport`][]) from a shaft-bearing assembly.

    **Arguments:**

    - `asm`: the [`hypoidjax.ShaftBearingAssembly`][].
    - `bearing_numbers`: labels for the observables (default ``1..n_b``).
    - `time_varying`: build the roller-orbit model.
    - `n_teeth`: the body's tooth count N (shaft speed = mesh frequency / N).
    - `n_samples`: cage positions per roller pass for the pass averages.
    - `damping_matrix`: 6x6 support damping (default zero).
    """
    check_int("support_from_assembly", "n_teeth", n_teeth, 1)
    check_int("support_from_assembly", "n_samples", n_samples, 1)
    nb = asm.n_bearings
    numbers = tuple(range(1, nb + 1)) if bearing_numbers is None else tuple(int(n) for n in bearing_numbers)
    if len(numbers) != nb:
        raise ValueError(f"`support_from_assembly(bearing_numbers=...)` got {numbers!r}; expected {nb} labels.")
    cdamp = jnp.zeros((6, 6)) if damping_matrix is None else _arr(damping_matrix)
    k_bar, rec, averaged, loads, a, w = _build(asm, n_samples)
    if not time_varying:
        return Support(k_bar, rec, averaged, loads, numbers, cdamp)
    return TimeVaryingSupport(k_bar, a, w, asm, 1.0 / n_teeth, rec, averaged, loads, numbers, cdamp)


@eqx.filter_jit
def _build(asm, n_samples: int):
    averaged = _pass_average(asm, n_samples)
    k_bar, rec = condensation(asm, averaged)
    a, w = _woodbury_terms(asm, averaged)
    return k_bar, rec, averaged, _operating_loads(asm), a, w


def exact_support_matrix(support: TimeVaryingSupport, t, omega):
    """The full condensation of the FE model with every bearing at its orbit position at `t` (6x6)."""
    asm = support.assembly
    return condensation(asm, asm.bearing_matrices(support.cage_angles(t, omega)))[0]
