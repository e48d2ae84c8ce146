"""System builders. The bridge from chapter 5 to chapter 3: a spatial mesh with rigid supports → the torsional pair.

With rigid supports only the spins θpz, θgz move, so ``δ = λ_pz θ_p + λ_gz θ_g`` and the
spatial model is exactly the physical two-DOF model of eq 3.1ff with ``λp = λ_pz``,
``λg = λ_gz`` (per flank), ``k = k_m``, ``c = c_m`` and ``e = e0`` (drive flank; the torsional
model has a single TE series). [`reduce_to_torsional`][] passes these to
[`hypoidjax.TorsionalGearPair.from_physical`][], which non-dimensionalises (eqs 3.19-3.31).
"""

import jax.numpy as jnp
import numpy as np

from .._components.mesh import MeshFlank, MeshModel
from .._fourier import FourierSeries
from .._validation import check_array
from .torsional import TorsionalGearPair


def spin_radius_series(flank: MeshFlank, body: str, n_samples: int = 64) -> FourierSeries:
    """λ_z of `body` ("p" or "g") as a Fourier series in the mesh phase (sampled and refitted)."""
    from .._fourier import fit_samples

    nh = (flank.stiffness.shape[0] - 1) // 2
    nh = max(nh, (flank.n_p.shape[1] - 1) // 2)
    phase = 2 * np.pi * np.arange(n_samples) / n_samples
    idx = 0 if body == "p" else 1
    vals = np.array([float(flank.rotation_radii(p)[idx][2]) for p in phase])
    return fit_samples(vals, nh)


def reduce_to_torsional(mesh: MeshModel, *, Ip, Ig, Tp, Tg=None, n_samples: int = 64, **kwargs) -> TorsionalGearPair:
    """The dimensionless [`hypoidjax.TorsionalGearPair`][] of a spatial mesh on rigid supports.

    **Arguments:** `Ip`, `Ig` spin inertias [kg m²]; `Tp` pinion torque [N m]; `Tg` [N m]
    (default ``(λgd1/λpd1) Tp``, static equilibrium); other keywords (`side_switch`,
    `g_switch`) pass through. The spin components λ_pz, λ_gz must be positive on both flanks
    (frames chosen so that positive spins close the drive flanks).
    """
    lam = {}
    for side in ("drive", "coast"):
        fl = getattr(mesh, side)
        for body in ("p", "g"):
            s = spin_radius_series(fl, body, n_samples)
            check_array(
                "reduce_to_torsional",
                f"{side} λ_{body}z (mean)",
                s.mean,
                lambda a: a > 0,
                "a positive spin rotation radius (frames: positive spins close the drive flank)",
            )
            lam[side, body] = s
    return TorsionalGearPair.from_physical(
        Ip=Ip,
        Ig=Ig,
        Tp=Tp,
        Tg=Tg,
        backlash=mesh.backlash,
        lam_pd=lam["drive", "p"],
        lam_gd=lam["drive", "g"],
        lam_pc=lam["coast", "p"],
        lam_gc=lam["coast", "g"],
        k_d=FourierSeries(mesh.drive.stiffness),
        k_c=FourierSeries(mesh.coast.stiffness),
        c_d=FourierSeries(mesh.drive.damping),
        c_c=FourierSeries(mesh.coast.damping),
        te=FourierSeries(mesh.drive.te),
        **kwargs,
    )


def rigid_support_matrices(mesh: MeshModel, masses, inertias, phase=0.0, flank: str = "drive", support_stiffness=None):
    """Linear 12-DOF ``(M, K)`` of pinion + gear, mean mesh stiffness at `phase`, on supports.

    `masses` (m_p, m_g) [kg]; `inertias` ``((Ipx, Ipy, Ipz), (Igx, Igy, Igz))`` [kg m²];
    `support_stiffness` ``(K_p, K_g)`` 6x6 (default: near-rigid 1e15 on the five non-spin DOFs).
    For checks of the reduction (same natural frequency, same static deflection).
    """
    fl = getattr(mesh, flank)
    hp, hg = fl.h_vectors(phase)
    h = jnp.concatenate([hp, hg])
    km = FourierSeries(fl.stiffness)(phase)
    if support_stiffness is None:
        rigid = jnp.diag(jnp.array([1e15] * 5 + [0.0]))
        support_stiffness = (rigid, rigid)
    K = km * jnp.outer(h, h)
    K = K.at[:6, :6].add(support_stiffness[0]).at[6:, 6:].add(support_stiffness[1])
    m = jnp.concatenate(
        [
            jnp.full(3, masses[0]),
            jnp.asarray(inertias[0], float),
            jnp.full(3, masses[1]),
            jnp.asarray(inertias[1], float),
        ]
    )
    return jnp.diag(m), K
