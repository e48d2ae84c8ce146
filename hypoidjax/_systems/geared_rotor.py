"""The 14-DOF geared rotor of chapter 5 (eqs 5.10-5.19) as an [`hypoidjax.Assembly`][].

DOFs in the text's order (eq 5.11)::

    [θE, xp, yp, zp, θpx, θpy, θpz, xg, yg, zg, θgx, θgy, θgz, θL]

Each body's six coordinates are in its own frame and **each body spins about its local z
axis** (θpz, θgz are the spins; the mesh, bearing and beam models use the same frames).
Components: engine and load [`hypoidjax.Inertia`][]s carrying the drive and load torques,
the input (kE, θE-θpz) and output (kL, θgz-θL) [`hypoidjax.TorsionalShaft`][]s, pinion and
gear [`hypoidjax.RigidBody`][]s, their shaft-bearing supports (time-invariant or
time-varying), the spatial mesh and a structural damping element.

**Torques in static equilibrium.** The mesh's spin loads are ``-λ_pz F_m`` and ``-λ_gz F_m``.
The chain engine-pinion-gear-load has one free rotation: ``θE = θpz = a``,
``θgz = θL = -a λ̄_pz/λ̄_gz`` leaves δ unchanged (drive-flank mean radii). The applied torques
do no work along it only if ``T_L = (λ̄_gz/λ̄_pz) T_E``; then the static mesh force is
``F̄ = T_E/λ̄_pz``. The rotation is reported by `rigid_modes()`.

**Damping model.** (i) The mesh damping c_m inside the mesh force (eq 5.17), usually set
from a mesh damping ratio, ``c_m = 2 ζ_m sqrt(k_m m_e)`` with the effective mass
``m_e = 1/(λ̄_pz²/I_pz + λ̄_gz²/I_gz)`` ([`mesh_damping`][]); (ii) modal damping of ratio
ζ_s on every elastic mode of the structure *without the mesh* (engine, shafts, bodies,
supports): ``C_s = M Φ diag(2 ζ_s ω_i) Φᵀ M`` with mass-normalised modes Φ, computed once
at build time and held as a [`hypoidjax.LinearElement`][] (a leaf: a parameter change made
later with `eqx.tree_at` does not update it; rebuild to change it).

**Units.** Components are SI; the solvers see the assembly scaled by half the backlash b
(length), ``τ = sqrt(m_e/k̄_m)`` (time: Ω = 1 is the torsional mesh natural frequency of the
rigidly supported pair) and m_e (mass), rotations of the pinion side (θE, θp·) in units of
``b/λ̄_pz`` and of the gear side in ``b/λ̄_gz``. Use `hz_to_omega` / `omega_to_hz` for mesh
frequencies and `observables` for SI outputs.
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._components.bodies import Inertia, LinearElement, RigidBody, TorsionalShaft
from .._components.mesh import MeshModel
from .._components.mesh_component import MeshComponent
from .._validation import check_nonnegative, check_positive
from .assembly import AbstractComponent, Assembly, Scaling


DOF_NAMES = (
    "theta_E",
    "x_p",
    "y_p",
    "z_p",
    "theta_px",
    "theta_py",
    "theta_pz",
    "x_g",
    "y_g",
    "z_g",
    "theta_gx",
    "theta_gy",
    "theta_gz",
    "theta_L",
)
"""Eq 5.11's order; spins are θpz and θgz (local z)."""

PINION = tuple(range(1, 7))
GEAR = tuple(range(7, 13))


def spin_radii(mesh: MeshModel):
    """Drive-flank mean spin rotation radii ``(λ̄_pz, λ̄_gz)`` [m]."""
    h = MeshComponent(mesh).h_mean("drive")
    return h[5], h[11]


def effective_mass(mesh: MeshModel, pinion_spin_inertia, gear_spin_inertia):
    """``m_e = 1/(λ̄_pz²/I_pz + λ̄_gz²/I_gz)`` [kg] of the rigidly supported pair."""
    lp, lg = spin_radii(mesh)
    return 1.0 / (lp**2 / pinion_spin_inertia + lg**2 / gear_spin_inertia)


def mesh_damping(mesh: MeshModel, pinion_spin_inertia, gear_spin_inertia, ratio):
    """``c_m = 2 ζ_m sqrt(k̄_m m_e)`` [N s/m] for the mesh damping ratio `ratio` ζ_m."""
    check_nonnegative("mesh_damping", "ratio", ratio)
    me = effective_mass(mesh, pinion_spin_inertia, gear_spin_inertia)
    return 2 * ratio * jnp.sqrt(mesh.drive.stiffness[0] * me)


def modal_damping_matrix(M, K, ratio, rtol: float = 1e-9):
    """``M Φ diag(2 ζ ω_i) Φᵀ M`` over the elastic modes of ``(M, K)`` (rigid modes undamped).

    Computed with SciPy from concrete matrices (a build-time constant).
    """
    import scipy.linalg  # deferred: 0.12 s of every import of hypoidjax otherwise

    m = np.asarray(M, float)
    k = np.asarray(K, float)
    lam, phi = scipy.linalg.eigh(0.5 * (k + k.T), 0.5 * (m + m.T))
    w = np.sqrt(np.clip(lam, 0.0, None))
    w[np.abs(lam) <= rtol * np.max(np.abs(lam))] = 0.0
    mp = m @ phi
    return jnp.asarray((mp * (2 * float(ratio) * w)) @ mp.T)


class GearedRotor(Assembly):
    """The 14-DOF geared rotor (eqs 5.10-5.19); build it with [`GearedRotor.build`][].

    An [`hypoidjax.Assembly`][] with the fixed component names ``engine, load, input_shaft,
    output_shaft, pinion, gear, pinion_support, gear_support, mesh, structural_damping`` on
    eq 5.11's DOFs. `time_invariant()` replaces time-varying supports by their roller-pass
    averages (what the harmonic balance uses); the time-varying version is for NI.
    """

    @classmethod
    def build(
        cls,
        *,
        mesh: MeshModel,
        pinion: RigidBody,
        gear: RigidBody,
        pinion_support: AbstractComponent,
        gear_support: AbstractComponent,
        engine_inertia,
        load_inertia,
        input_stiffness,
        output_stiffness,
        engine_torque,
        structural_damping_ratio=0.02,
    ) -> "GearedRotor":
        """Assemble the rotor.

        **Arguments** (SI):

        - `mesh`: the [`hypoidjax.MeshModel`][] (its damping is the mesh damping).
        - `pinion`, `gear`: [`hypoidjax.RigidBody`][]s.
        - `pinion_support`, `gear_support`: 6-coordinate support components
          ([`hypoidjax.Support`][] or [`hypoidjax.TimeVaryingSupport`][]).
        - `engine_inertia`, `load_inertia`: I_E, I_L [kg m²].
        - `input_stiffness`, `output_stiffness`: k_E, k_L [N m/rad].
        - `engine_torque`: T_E [N m] > 0 (drive flank loaded); the load torque is set for
          static equilibrium, ``T_L = (λ̄_gz/λ̄_pz) T_E``.
        - `structural_damping_ratio`: ζ_s of the mesh-free structure's elastic modes.
        """
        w = "GearedRotor.build"
        for name, v in (
            ("engine_inertia", engine_inertia),
            ("load_inertia", load_inertia),
            ("input_stiffness", input_stiffness),
            ("output_stiffness", output_stiffness),
        ):
            check_positive(w, name, v)
        check_positive(w, "engine_torque", engine_torque)
        check_nonnegative(w, "structural_damping_ratio", structural_damping_ratio)
        for name, c in (("pinion_support", pinion_support), ("gear_support", gear_support)):
            if not isinstance(c, AbstractComponent) or c.ndof_local != 6:
                raise ValueError(
                    f"`{w}({name}=...)` got {type(c).__name__}; expected a 6-coordinate support component."
                )
        lp, lg = spin_radii(mesh)
        check_positive(w, "mesh λ̄_pz (drive flank)", lp)
        check_positive(w, "mesh λ̄_gz (drive flank)", lg)
        t_e = jnp.asarray(engine_torque, float)
        comps = [
            Inertia(engine_inertia, t_e),
            Inertia(load_inertia, t_e * lg / lp),
            TorsionalShaft(input_stiffness),
            TorsionalShaft(output_stiffness),
            pinion,
            gear,
            pinion_support,
            gear_support,
        ]
        maps = [(0,), (13,), (0, 6), (12, 13), PINION, GEAR, PINION, GEAR]
        names = [
            "engine",
            "load",
            "input_shaft",
            "output_shaft",
            "pinion",
            "gear",
            "pinion_support",
            "gear_support",
        ]
        dry = Assembly(comps, maps, DOF_NAMES, names)
        c_s = modal_damping_matrix(
            dry._assembled_numpy("mass"), dry.time_invariant()._assembled_numpy("stiffness"), structural_damping_ratio
        )
        comps += [MeshComponent(mesh), LinearElement(jnp.zeros((14, 14)), c_s, jnp.zeros((14, 14)))]
        maps += [PINION + GEAR, tuple(range(14))]
        names += ["mesh", "structural_damping"]
        scaling = rotor_scaling(mesh, pinion.spin_inertia, gear.spin_inertia)
        return cls(tuple(comps), tuple(maps), DOF_NAMES, tuple(names), scaling)

    @property
    def mesh(self) -> MeshModel:
        return self.component("mesh").mesh

    def static_mesh_force(self):
        """``F̄ = T_E / λ̄_pz`` [N]."""
        lp, _ = spin_radii(self.mesh)
        return self.component("engine").torque / lp

    def natural_frequencies(self, n: int | None = None):
        """Undamped natural frequencies [Hz] and SI mode shapes ``(14, k)`` of the linear structure.

        The structure has the mesh's reference spring and the orbit-averaged supports; the
        rigid rotation is left out. Mode shapes are mass-normalised in SI.
        """
        return linear_modes(self, n)


def rotor_scaling(mesh: MeshModel, pinion_spin_inertia, gear_spin_inertia) -> Scaling:
    """Internal units of the rotor (module docstring): b, ``sqrt(m_e/k̄_m)``, m_e, ``b/λ̄``."""
    lp, lg = spin_radii(mesh)
    b = mesh.backlash
    me = effective_mass(mesh, pinion_spin_inertia, gear_spin_inertia)
    tau = jnp.sqrt(me / mesh.drive.stiffness[0])
    one = jnp.ones(())
    s = jnp.stack([b / lp] + [b * one] * 3 + [b / lp] * 3 + [b * one] * 3 + [b / lg] * 4)
    return Scaling(s, b, tau, me)


def linear_modes(system: Assembly, n: int | None = None):
    """Natural frequencies [Hz] and mass-normalised SI mode shapes of an assembly's linear structure.

    Uses the orbit-averaged structure (`time_invariant()`), leaves out the rigid modes, and
    returns the lowest `n` (default all).
    """
    ti = system.time_invariant()
    m = ti._assembled_numpy("mass")
    k = ti._assembled_numpy("stiffness")
    import scipy.linalg

    lam, phi = scipy.linalg.eigh(0.5 * (k + k.T), 0.5 * (m + m.T))
    keep = np.arange(system.n_rigid, lam.size)
    if n is not None:
        keep = keep[:n]
    return np.sqrt(np.clip(lam[keep], 0.0, None)) / (2 * np.pi), phi[:, keep]


@eqx.filter_jit
def mesh_coordinate(system: Assembly, q):
    """Drive-flank δ = h_d·q [m] of internal states `q` (..., ndof)."""
    idx = np.asarray(system.dof_maps[system.component_names.index("mesh")])
    h = system.component("mesh").h_mean("drive")
    return jax.vmap(lambda qi: h @ (qi * system.scaling.coordinate)[idx])(q.reshape(-1, system.ndof)).reshape(
        q.shape[:-1]
    )
