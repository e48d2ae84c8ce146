"""Spatial single-point mesh model of a hypoid or spiral bevel pair (eqs 5.14-5.19).

Each flank (drive, coast) holds periodic functions of the **mesh phase** ``φ = N_p θ_p``
(pinion roll angle θ_p times the pinion tooth count, one period per mesh cycle), as
coefficient arrays in the [`hypoidjax.FourierSeries`][] layout ``[mean, cos 1, sin 1, ...]``:

- `stiffness` k_m [N/m], `damping` c_m [N s/m], unloaded transmission error `te` e0 [m];
- line of action `n_p` and mesh point `r_p` [m] in the pinion frame Sp, `n_g`, `r_g` in the
  gear frame Sg (each ``(3, ncoeff)``).

**Frames and signs.** Each body spins about its own z axis (bearing and beam axes are z too).
`n_p` is the direction of the force the pinion exerts on the gear, in Sp; `n_g` is the
direction of the force the gear exerts on the pinion (``-n``), in Sg. With
``λ_l = r_l × n_l`` and ``h_l = [n_l, λ_l]`` the dynamic transmission error

$$\\delta = h_p\\cdot q_p + h_g\\cdot q_g,\\qquad q_l = [x, y, z, θx, θy, θz]_l$$

is the approach of the two tooth surfaces along the line of action, so it grows as the
drive flanks close; the generalised mesh forces are ``-h_l F_m`` (eq 5.15). The **coast**
flank is stored in the same sense (its `n` is minus the coast contact force direction), so
``δ`` keeps one meaning and the dead zone ``f(δ - e0; b)`` of eq 5.19 covers both flanks.
Frames must make ``λ_pz, λ_gz > 0`` on the drive flank (positive spins close the drive
flanks); [`hypoidjax.reduce_to_torsional`][] checks it.

Evaluated unit vectors are renormalised (a truncated Fourier series of a unit vector is not
exactly unit).
"""

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Float

from .._fourier import series_value
from .._physics import backlash as deadzone
from .._validation import check_array, check_finite, check_positive


_arr = lambda a: jnp.asarray(a, float)


def _vec_coeffs(v):
    v = jnp.asarray(v, float)
    return v[:, None] if v.ndim == 1 else v


def _eval(coeffs, phase, derivative=0):
    """Evaluate coefficient rows at `phase` (scalar): ``(...,)`` for ``(..., ncoeff)``."""
    if coeffs.ndim == 1:
        return series_value(coeffs, phase, derivative)
    return jnp.stack([series_value(c, phase, derivative) for c in coeffs])


class MeshFlank(eqx.Module):
    """One flank's periodic mesh parameters (see the module docstring for frames and signs).

    Scalars / 3-vectors are accepted for constant parameters.
    """

    stiffness: Float[Array, " ncoeff"] = eqx.field(converter=lambda a: jnp.atleast_1d(_arr(a)))
    damping: Float[Array, " ncoeff"] = eqx.field(converter=lambda a: jnp.atleast_1d(_arr(a)))
    te: Float[Array, " ncoeff"] = eqx.field(converter=lambda a: jnp.atleast_1d(_arr(a)))
    n_p: Float[Array, "3 ncoeff"] = eqx.field(converter=_vec_coeffs)
    r_p: Float[Array, "3 ncoeff"] = eqx.field(converter=_vec_coeffs)
    n_g: Float[Array, "3 ncoeff"] = eqx.field(converter=_vec_coeffs)
    r_g: Float[Array, "3 ncoeff"] = eqx.field(converter=_vec_coeffs)

    def __check_init__(self):
        w = "MeshFlank"
        for name in ("stiffness", "damping", "te", "n_p", "r_p", "n_g", "r_g"):
            v = getattr(self, name)
            if v.shape[-1] % 2 != 1 or (name[:2] in ("n_", "r_") and (v.ndim != 2 or v.shape[0] != 3)):
                raise ValueError(
                    f"`{w}({name}=...)` got shape {v.shape}; expected "
                    f"{'(3, ncoeff)' if name[:2] in ('n_', 'r_') else '(ncoeff,)'} with odd ncoeff."
                )
            check_finite(w, name, v)
        check_positive(w, "stiffness[0] (mean)", self.stiffness[0])
        check_array(w, "damping[0] (mean)", self.damping[0], lambda a: a >= 0, "a mean >= 0")
        for name in ("n_p", "n_g"):
            mean = getattr(self, name)[:, 0]
            check_array(
                w,
                f"{name} (mean)",
                jnp.linalg.norm(mean),
                lambda a: (a > 0.5) & (a < 1.5),
                "a (nearly) unit mean vector",
            )

    @classmethod
    def constant(cls, stiffness, damping, n_p, r_p, n_g, r_g, te=0.0) -> "MeshFlank":
        return cls(stiffness, damping, te, n_p, r_p, n_g, r_g)

    def geometry(self, phase):
        """``(n_p, r_p, n_g, r_g)`` at mesh phase `phase`, unit vectors renormalised."""
        n_p, n_g = _eval(self.n_p, phase), _eval(self.n_g, phase)
        return (n_p / jnp.linalg.norm(n_p), _eval(self.r_p, phase), n_g / jnp.linalg.norm(n_g), _eval(self.r_g, phase))

    def h_vectors(self, phase):
        """``(h_p, h_g)``, each 6 entries ``[n, r × n]`` (eqs 5.14, 5.16)."""
        n_p, r_p, n_g, r_g = self.geometry(phase)
        return jnp.concatenate([n_p, jnp.cross(r_p, n_p)]), jnp.concatenate([n_g, jnp.cross(r_g, n_g)])

    def rotation_radii(self, phase):
        """``(λ_p, λ_g)`` directional rotation radii [m] (eq 5.14)."""
        hp, hg = self.h_vectors(phase)
        return hp[3:], hg[3:]


class MeshModel(eqx.Module):
    """Drive and coast flanks plus half backlash: the mesh force of eq 5.17.

    - `drive`, `coast`: [`MeshFlank`][]s.
    - `backlash`: half backlash b [m] (total 2b), > 0.
    - `n_teeth_pinion`: N_p (static), mesh phase = N_p × pinion roll angle.
    - `side_switch`: the drive flank's parameters are used while ``δ - e0 >= side_switch · b``
      (default -1, the text's convention, as in the torsional model).
    """

    drive: MeshFlank
    coast: MeshFlank
    backlash: Float[Array, ""] = eqx.field(converter=_arr)
    n_teeth_pinion: int = eqx.field(static=True, default=1)
    side_switch: Float[Array, ""] = eqx.field(converter=_arr, default=-1.0)

    def __check_init__(self):
        check_positive("MeshModel", "backlash", self.backlash)
        if not isinstance(self.n_teeth_pinion, int) or self.n_teeth_pinion < 1:
            raise ValueError(f"`MeshModel(n_teeth_pinion=...)` got {self.n_teeth_pinion!r}; expected an integer >= 1.")

    def mesh_phase(self, pinion_roll_angle):
        return self.n_teeth_pinion * _arr(pinion_roll_angle)

    def delta(self, q_p, q_g, phase, flank: str = "drive"):
        """Dynamic transmission error ``δ = h_p·q_p + h_g·q_g`` [m] (eq 5.18) with one flank's h."""
        hp, hg = getattr(self, flank).h_vectors(phase)
        return hp @ q_p + hg @ q_g

    def force(self, q_p, v_p, q_g, v_g, phase, phase_rate):
        """Mesh force F_m [N] (eq 5.17) and the flank's ``(h_p, h_g)``.

        `phase_rate` is dφ/dt [rad/s] (for ``e0' = (de0/dφ) φ'``). The flank is chosen with the
        drive-flank δ; ``λ'`` terms are neglected (the text's assumption).
        """
        hp_d, hg_d = self.drive.h_vectors(phase)
        x_d = hp_d @ q_p + hg_d @ q_g - series_value(self.drive.te, phase)
        use_drive = x_d >= self.side_switch * self.backlash

        def flank_force(fl):
            hp, hg = fl.h_vectors(phase)
            d, dd = hp @ q_p + hg @ q_g, hp @ v_p + hg @ v_g
            e0, de0 = series_value(fl.te, phase), series_value(fl.te, phase, 1) * phase_rate
            k, c = series_value(fl.stiffness, phase), series_value(fl.damping, phase)
            return k * deadzone(d - e0, self.backlash) + c * (dd - de0), hp, hg

        fd, hpd, hgd = flank_force(self.drive)
        fc, hpc, hgc = flank_force(self.coast)
        pick = lambda a, b: jnp.where(use_drive, a, b)
        return pick(fd, fc), pick(hpd, hpc), pick(hgd, hgc)

    def generalised_forces(self, q_p, v_p, q_g, v_g, phase, phase_rate):
        """``(-h_p F_m, -h_g F_m)``: the mesh loads on pinion and gear (eq 5.15)."""
        fm, hp, hg = self.force(q_p, v_p, q_g, v_g, phase, phase_rate)
        return -hp * fm, -hg * fm
