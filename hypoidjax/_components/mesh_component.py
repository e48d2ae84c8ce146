"""The spatial mesh of eqs 5.14-5.19 as a component on the pinion's and gear's 12 coordinates.

Local coordinates ``[q_p, q_g]``, each ``[x, y, z, θx, θy, θz]`` in the body's own frame
(spin about local z, see [`hypoidjax.MeshModel`][] for frames and signs). The mesh phase is
``φ = ω t`` (ω the mesh frequency [rad/s]).

**Reference spring and damper.** `stiffness()` holds ``k_ref h₀ h₀ᵀ`` and `damping()`
``c_ref h₀ h₀ᵀ``, with ``k_ref``, ``c_ref`` the drive flank's mean stiffness and damping and
``h₀`` its mean ``[n, r × n]`` vectors: the linear structure then has the mesh's mean stiffness
(a regular compliance except along the free rotation) and its mean damping. The reduced force
carries only the difference, ``g = -h F_m + h₀ h₀ᵀ (k_ref q + c_ref q')`` projected on the
basis, which vanishes in contact with constant coefficients. The damper matters to Floquet:
the structured monodromy treats the linear part exactly and collocates only ``g``'s Jacobian,
and with the whole mesh damping left in ``g`` the default 64 steps had multiplier errors up
to 5e-3 on the coupled driveline at 50 Hz (below 1e-8 with it, `tests/test_driveline.py`).

**Basis.** With a constant line of action and mesh point on each flank (one Fourier
coefficient in `n_p`, `r_p`, `n_g`, `r_g`) the mesh force acts through ``m = 2`` coordinates,
``z = [h_d·q, h_c·q]`` (drive and coast geometry); stiffness, damping and transmission error
may vary with φ. A time-varying geometry uses the identity basis (m = 12).
"""

import equinox as eqx
import jax.numpy as jnp

from .._fourier import series_value
from .._physics import backlash as deadzone
from .._systems.assembly import AbstractReducedComponent
from .mesh import MeshModel


def _constant_geometry(mesh: MeshModel) -> bool:
    return all(
        getattr(fl, name).shape[1] == 1 for fl in (mesh.drive, mesh.coast) for name in ("n_p", "r_p", "n_g", "r_g")
    )


def _constant_coefficients(mesh: MeshModel) -> bool:
    """Constant geometry, stiffness and damping on both flanks (one Fourier coefficient each)."""
    flanks = (mesh.drive, mesh.coast)
    coefficients = (getattr(fl, n).shape[-1] for fl in flanks for n in ("stiffness", "damping"))
    return _constant_geometry(mesh) and all(c == 1 for c in coefficients)


class MeshComponent(AbstractReducedComponent):
    """A [`hypoidjax.MeshModel`][] on 12 local coordinates ``[q_p, q_g]`` (eqs 5.15-5.19).

    - `mesh`: the mesh model (both flanks, half backlash b, side switch).
    - `constant_geometry`: static; set from the shapes of the flanks' geometry series.

    Observables: ``mesh_force`` F_m [N] (eq 5.17, the flank in contact), ``dte`` the dynamic
    transmission error δ = h_d·q [m] (drive-flank geometry, eq 5.18) and ``mesh_deflection``
    δ − e0 [m].
    """

    mesh: MeshModel
    constant_geometry: bool = eqx.field(static=True, default=None)

    def __post_init__(self):
        if self.constant_geometry is None:
            self.constant_geometry = _constant_geometry(self.mesh)

    @property
    def ndof_local(self) -> int:
        return 12

    def h_mean(self, flank: str = "drive"):
        """The flank's mean ``[h_p, h_g]`` (12,) from the mean geometry."""
        fl = getattr(self.mesh, flank)
        n_p, r_p, n_g, r_g = fl.n_p[:, 0], fl.r_p[:, 0], fl.n_g[:, 0], fl.r_g[:, 0]
        n_p, n_g = n_p / jnp.linalg.norm(n_p), n_g / jnp.linalg.norm(n_g)
        return jnp.concatenate([n_p, jnp.cross(r_p, n_p), n_g, jnp.cross(r_g, n_g)])

    @property
    def reference_stiffness(self):
        """``k_ref``: the drive flank's mean stiffness [N/m]."""
        return self.mesh.drive.stiffness[0]

    @property
    def reference_damping(self):
        """``c_ref``: the drive flank's mean damping [N s/m]."""
        return self.mesh.drive.damping[0]

    def stiffness(self):
        h = self.h_mean("drive")
        return self.reference_stiffness * jnp.outer(h, h)

    def damping(self):
        h = self.h_mean("drive")
        return self.reference_damping * jnp.outer(h, h)

    def basis(self):
        if self.constant_geometry:
            return jnp.stack([self.h_mean("drive"), self.h_mean("coast")], axis=1)
        return jnp.eye(12)

    def _flank_force(self, flank: str, z, zdot, phase, rate):
        fl = getattr(self.mesh, flank)
        e0, de0 = series_value(fl.te, phase), series_value(fl.te, phase, 1) * rate
        k, c = series_value(fl.stiffness, phase), series_value(fl.damping, phase)
        return k * deadzone(z - e0, self.mesh.backlash) + c * (zdot - de0), z - e0

    def _h_vectors(self, phase):
        """Drive and coast flanks' ``h = [h_p; h_g]`` (12,) at mesh phase `phase` (means if constant)."""
        if self.constant_geometry:
            return self.h_mean("drive"), self.h_mean("coast")
        hpd, hgd = self.mesh.drive.h_vectors(phase)
        hpc, hgc = self.mesh.coast.h_vectors(phase)
        return jnp.concatenate([hpd, hgd]), jnp.concatenate([hpc, hgc])

    def mesh_force(self, t, q, v, omega):
        """``(F_m, use_drive, δ_d, δ_d - e0_d)`` at local state `q`, `v` (SI)."""
        phase = omega * t
        hd, hc = self._h_vectors(phase)
        fd, xd = self._flank_force("drive", hd @ q, hd @ v, phase, omega)
        fc, _ = self._flank_force("coast", hc @ q, hc @ v, phase, omega)
        use_drive = xd >= self.mesh.side_switch * self.mesh.backlash
        return jnp.where(use_drive, fd, fc), use_drive, hd @ q, xd, hd, hc

    def reduced_force(self, t, z, zdot, omega):
        kref, cref = self.reference_stiffness, self.reference_damping
        if self.constant_geometry:
            phase = omega * t
            fd, xd = self._flank_force("drive", z[0], zdot[0], phase, omega)
            fc, _ = self._flank_force("coast", z[1], zdot[1], phase, omega)
            use_drive = xd >= self.mesh.side_switch * self.mesh.backlash
            ref = kref * z[0] + cref * zdot[0]
            return jnp.stack([jnp.where(use_drive, -fd, 0.0) + ref, jnp.where(use_drive, 0.0, -fc)])
        fm, use_drive, _, _, hd, hc = self.mesh_force(t, z, zdot, omega)
        h0 = self.h_mean("drive")
        return -jnp.where(use_drive, hd, hc) * fm + h0 * (kref * (h0 @ z) + cref * (h0 @ zdot))

    def jacobian_piecewise_constant(self) -> bool:
        """True for constant stiffness, damping and geometry (the transmission error may vary:
        it forces the system and moves the switches but is not in the Jacobians)."""
        return _constant_coefficients(self.mesh)

    def switch_functions(self, t, q, omega):
        """Where `mesh_force` changes branch: the drive flank's contact ``x_d = b``, the coast
        flank's ``x_c = -b`` and the flank switch ``x_d = s b``, with ``x = h(φ)·q - e0(φ)``
        each flank's deflection less its unloaded transmission error at the mesh phase
        ``φ = Ω t`` (the same expressions as the force)."""
        phase = omega * t
        hd, hc = self._h_vectors(phase)
        xd = hd @ q - series_value(self.mesh.drive.te, phase)
        xc = hc @ q - series_value(self.mesh.coast.te, phase)
        b = self.mesh.backlash
        return jnp.stack([xd - b, xc + b, xd - self.mesh.side_switch * b])

    def observables(self, t, q, v, omega):
        fm, _, dte, x, _, _ = self.mesh_force(t, q, v, omega)
        return {"mesh_force": fm, "dte": dte, "mesh_deflection": x}
