"""Shaft-bearing supports of a gear body as components (eq 5.6, section 5.2.4).

A support ties a rigid body's six coordinates ``[x, y, z, θx, θy, θz]`` (spin about local z)
to ground through the condensed stiffness of its [`hypoidjax.ShaftBearingAssembly`][]; the
spin row and column are zero (the bearings do not resist spin).

**Time-invariant** ([`Support`][]): the support matrix with every bearing's stiffness
averaged over its own roller pass (the orbit average used by the harmonic balance).

**Time-varying** ([`TimeVaryingSupport`][]): each bearing's rollers orbit at the cage speed
(eq 5.9) with the shaft speed ``ω_shaft = ω / N`` (ω the mesh frequency, N the body's tooth
count), so bearing j's stiffness is periodic in its roller-pass phase
``φ_j = Z_j κ_j ω t / N`` (κ_j the cage speed ratio, Z_j rollers). The support matrix is
evaluated cheaply as

$$K_s(t) = \\bar K + \\sum_j \\Delta K_j(\\varphi_j),$$

``ΔK_j`` the exact condensation with bearing j at its orbit position and the others at
their averages, minus the all-averaged condensation ``K̄``, fitted by a Fourier series of
`n_harmonics` harmonics in φ_j. The cross terms (two bearings varying at once) are dropped;
[`support_fit_error`][] measures them against the exact condensation.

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

from .._fourier import basis as fourier_basis
from .._systems.assembly import AbstractComponent, AbstractReducedComponent, AbstractTimeVaryingComponent
from .._validation import check_finite, check_int, check_positive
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
    us = -jnp.linalg.solve(kss, ksm)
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


def _bearing_at(asm: ShaftBearingAssembly, j: int, cage_angle, averaged):
    return averaged.at[j].set(asm.bearings[j].stiffness_6x6(asm.bearing_displacements[j], cage_angle))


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
    """Support whose bearings' stiffness follows the roller orbit (eq 5.9); see the module docstring.

    - `mean`: 6x6 orbit-averaged support matrix (in `stiffness()`).
    - `variation`: ``(n_b, 2H+1, 5, 5)`` Fourier coefficients of ``ΔK_j`` in φ_j (mean removed
      into `mean`).
    - `pass_rates`: ``(n_b,)`` dφ_j/dω t = ``Z_j κ_j / N`` (roller-pass phase per mesh phase).
    - `assembly`: the [`hypoidjax.ShaftBearingAssembly`][] (exact reactions at each instant).
    - `recovery`, `bearing_matrices`, `operating_loads`, `bearing_numbers`, `damping_matrix`:
      as for [`Support`][] (orbit-averaged values).

    The time-varying rest ``-(K_s(t) - mean) q`` acts through the five non-spin coordinates.
    """

    mean: Float[Array, "6 6"] = eqx.field(converter=_arr)
    variation: Float[Array, "nb ncoeff 5 5"] = eqx.field(converter=_arr)
    pass_rates: Float[Array, " nb"] = eqx.field(converter=_arr)
    assembly: ShaftBearingAssembly
    recovery: Float[Array, "nb 5 5"] = eqx.field(converter=_arr)
    bearing_matrices: Float[Array, "nb 6 6"] = eqx.field(converter=_arr)
    operating_loads: Float[Array, "nb 5"] = eqx.field(converter=_arr)
    bearing_numbers: tuple[int, ...] = eqx.field(static=True)
    damping_matrix: Float[Array, "6 6"] = eqx.field(converter=_arr)

    @property
    def ndof_local(self) -> int:
        return 6

    @property
    def n_harmonics(self) -> int:
        return (self.variation.shape[1] - 1) // 2

    def stiffness(self):
        return self.mean

    def damping(self):
        return self.damping_matrix

    def basis(self):
        return jnp.eye(6)[:, :5]

    def phases(self, t, omega):
        """Roller-pass phases φ_j [rad] of every bearing at time `t` [s], mesh frequency `omega` [rad/s]."""
        return self.pass_rates * omega * t

    def variation_at(self, t, omega):
        """``Σ_j ΔK_j(φ_j(t))`` (5x5)."""
        e = fourier_basis(self.phases(t, omega), self.n_harmonics)
        return jnp.einsum("jc,jcab->ab", e, self.variation)

    def matrix_at(self, t, omega):
        """The 6x6 support matrix at time `t` (mean plus the fitted variation)."""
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

    def cage_angles(self, t, omega):
        """Cage angle of each bearing [rad] (φ_j / Z_j)."""
        z = jnp.asarray([b.n_elements for b in self.assembly.bearings], float)
        return self.phases(t, omega) / z

    def reactions(self, t, q, omega):
        """Exact bearing loads ``(n_b, 5)`` with every bearing at its orbit position at time `t`."""
        asm = self.assembly
        kb = asm.bearing_matrices(self.cage_angles(t, omega))
        _, rec = condensation(asm, kb)
        return bearing_reactions(rec, kb, self.operating_loads, q)

    def observables(self, t, q, v, omega):
        del v
        return _reaction_dict(self.bearing_numbers, self.reactions(t, q, omega))


def support_from_assembly(
    asm: ShaftBearingAssembly,
    bearing_numbers=None,
    *,
    time_varying: bool = False,
    n_teeth: int = 1,
    n_harmonics: int = 4,
    n_samples: int = 32,
    damping_matrix=None,
):
    """A [`Support`][] (or [`TimeVaryingSupport`][]) from a shaft-bearing assembly.

    **Arguments:**

    - `asm`: the [`hypoidjax.ShaftBearingAssembly`][].
    - `bearing_numbers`: labels for the observables (default ``1..n_b``).
    - `time_varying`: build the roller-orbit model.
    - `n_teeth`: the body's tooth count N (shaft speed = mesh frequency / N).
    - `n_harmonics`: H of each bearing's fit; `n_samples`: samples per roller pass (> 2H).
    - `damping_matrix`: 6x6 support damping (default zero).
    """
    check_int("support_from_assembly", "n_teeth", n_teeth, 1)
    check_int("support_from_assembly", "n_harmonics", n_harmonics, 0)
    check_int("support_from_assembly", "n_samples", n_samples, 2 * n_harmonics + 1)
    nb = asm.n_bearings
    numbers = tuple(range(1, nb + 1)) if bearing_numbers is None else tuple(int(n) for n in bearing_numbers)
    if len(numbers) != nb:
        raise ValueError(f"`support_from_assembly(bearing_numbers=...)` got {numbers!r}; expected {nb} labels.")
    cdamp = jnp.zeros((6, 6)) if damping_matrix is None else _arr(damping_matrix)
    k_bar, rec, averaged, loads, coeffs = _fit(asm, n_harmonics, n_samples, time_varying)
    if not time_varying:
        return Support(k_bar, rec, averaged, loads, numbers, cdamp)
    mean = k_bar.at[:5, :5].add(jnp.sum(coeffs[:, 0], axis=0))
    coeffs = coeffs.at[:, 0].set(0.0)
    rates = jnp.stack([b.n_elements * b.cage_speed_ratio() / n_teeth for b in asm.bearings])
    return TimeVaryingSupport(mean, coeffs, rates, asm, rec, averaged, loads, numbers, cdamp)


@eqx.filter_jit
def _fit(asm, n_harmonics: int, n_samples: int, time_varying: bool):
    averaged = _pass_average(asm, n_samples)
    k_bar, rec = condensation(asm, averaged)
    loads = _operating_loads(asm)
    if not time_varying:
        return k_bar, rec, averaged, loads, None
    phase = 2 * np.pi * np.arange(n_samples) / n_samples
    proj = jnp.asarray(np.linalg.pinv(fourier_basis(phase, n_harmonics)))
    coeffs = []
    for j, b in enumerate(asm.bearings):
        cage = jnp.asarray(phase) / b.n_elements
        ks = jax.vmap(lambda c: condensation(asm, _bearing_at(asm, j, c, averaged))[0][:5, :5])(cage)
        coeffs.append(jnp.einsum("cn,nab->cab", proj, ks - k_bar[:5, :5]))
    return k_bar, rec, averaged, loads, jnp.stack(coeffs)


def exact_support_matrix(support: TimeVaryingSupport, t, omega):
    """The exact condensation (all bearings at their orbit positions at time `t`), 6x6."""
    asm = support.assembly
    return condensation(asm, asm.bearing_matrices(support.cage_angles(t, omega)))[0]


@eqx.filter_jit
def _fit_error(support, t, omega):
    exact = jax.vmap(lambda ti: exact_support_matrix(support, ti, omega))(t)
    fit = jax.vmap(lambda ti: support.matrix_at(ti, omega))(t)
    return jnp.max(jnp.abs(fit - exact)) / jnp.max(jnp.abs(exact - support.mean))


def support_fit_error(support: TimeVaryingSupport, omega=1.0, n_times: int = 64, span=None):
    """Max |fitted − exact| support entry over `n_times` instants, relative to max |exact − mean|.

    `span` [s] defaults to the longest roller-pass period; the error contains the dropped
    cross terms and the Fourier truncation.
    """
    check_positive("support_fit_error", "omega", omega)
    if span is None:
        span = 2 * jnp.pi / (jnp.min(support.pass_rates) * omega)
    return _fit_error(support, jnp.linspace(0.0, span, n_times), _arr(omega))
