"""Rolling-element bearings after Lim and Singh (1990), with time-varying orbit (section 5.2.4).

**Coordinates.** The bearing axis is local z. The mean bearing displacement (inner ring
relative to outer ring) is ``d = [δx, δy, δz, βx, βy]`` [m, m, m, rad, rad]; the spin is
free (eq 5.9's text: "free to rotate about the z-axis"). The load vector is
``F = [Fx, Fy, Fz, Mx, My]`` [N, N m], the load the rolling elements transmit (a restoring
force ``-F`` on the shaft); the stiffness ``K = ∂F/∂d`` (eqs 5.7-5.8) is its autodiff Jacobian.

**Lim and Singh (1990), J. Sound Vib. 139(2), 179-199.** Element ``j`` at orbit angle ψ_j with
pitch radius ``r_p`` sees the radial and axial approaches

$$\\delta_{rj} = \\delta_x\\cos\\psi_j + \\delta_y\\sin\\psi_j - c_r,\\qquad
\\delta_{zj} = \\delta_z + r_p(\\beta_x\\sin\\psi_j - \\beta_y\\cos\\psi_j)$$

(a tilt ``βy`` about +y lifts the point at ψ = 0 by ``-r_p βy``). For roller bearings (line
contact, contact angle fixed at α0) the normal approach is
``δ_j = δ_rj cos α0 + δ_zj sin α0``; for ball bearings (point contact) the contact angle
changes with load, ``δ_j = A_j - A0`` with
``A_j = |(A0 cos α0 + δ_rj, A0 sin α0 + δ_zj)|`` and A0 the unloaded distance between the
raceway curvature centres. Hertz: ``Q_j = K_n max(δ_j, 0)^n`` with ``n = 10/9`` (line) or
``3/2`` (point), and the element load acts along its contact normal
``(cos α_j cos ψ_j, cos α_j sin ψ_j, sin α_j)`` at radius ``r_p``:

$$F_x = \\sum Q_j\\cos\\alpha_j\\cos\\psi_j,\\ F_y = \\sum Q_j\\cos\\alpha_j\\sin\\psi_j,\\
F_z = \\sum Q_j\\sin\\alpha_j,\\ M_x = \\sum r_p Q_j\\sin\\alpha_j\\sin\\psi_j,\\
M_y = -\\sum r_p Q_j\\sin\\alpha_j\\cos\\psi_j.$$

This load vector is the gradient of the potential ``Σ K_n δ_j^{n+1}/(n+1)``, so ``K`` is
symmetric (tested).

**Load-deflection constant, roller (ISO/TS 16281:2008, as DIN 26281).** For a roller of
effective length ``L_we`` [mm] the total (inner plus outer raceway) line-contact law is
``Q = 35948 L_we^{8/9} δ^{10/9}`` [N, mm] (the standard applies it per slice, ``c_s = c_L/n_s``
with ``n_s`` slices; for an uncrowned, untilted roller the slices add up to the same law). In
SI: ``K_n = 3.5948e10 L_we^{8/9}`` [N/m^{10/9}] with ``L_we`` in m. Ball bearings take
``K_n`` directly.

**Orbit (eq 5.9), pure rolling.** ``ψ_s(t) = ½(1 - (r_b/r_p) cos α0) Ω_z t + 2π(s-1)/Z``; the
first bracket times ``Ω_z`` is the cage speed. Following the text, the load (hence the mean
displacement) is held at its operating point and only the orbital positions change.
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .. import _linalg
from .._validation import check_array, check_nonnegative, check_positive


_arr = lambda a: jnp.asarray(a, float)

ISO_TS_16281_LINE = 3.5948e10
"""ISO/TS 16281 roller constant: ``K_n = 3.5948e10 · L_we^{8/9}`` [N/m^{10/9}], L_we in m."""

EXPONENT = {"roller": 10.0 / 9.0, "ball": 1.5}


def iso_line_contact_constant(roller_length):
    """ISO/TS 16281 load-deflection constant of a roller, ``35948 L_we^{8/9}`` N/mm^{10/9}, in SI."""
    check_positive("iso_line_contact_constant", "roller_length", roller_length)
    return ISO_TS_16281_LINE * _arr(roller_length) ** (8.0 / 9.0)


class RollingBearing(eqx.Module):
    """A single-row rolling-element bearing: Lim and Singh's 5-DOF load-displacement law.

    **Arguments:**

    - `n_elements`: number of rolling elements Z (static, >= 3).
    - `pitch_radius`: r_p [m] (roller: pitch radius; ball: inner raceway curvature-centre radius).
    - `contact_angle`: unloaded contact angle α0 [rad], in (0, π/2).
    - `stiffness_constant`: K_n [N/m^n]; build rollers with [`RollingBearing.tapered_roller`][]
      to get the ISO/TS 16281 value from the roller length.
    - `kind`: ``"roller"`` (line contact, n = 10/9) or ``"ball"`` (point contact, n = 3/2), static.
    - `element_radius`: rolling-element radius r_b [m], for the orbit kinematics (eq 5.9).
    - `radial_clearance`: c_r [m], ≥ 0 (default 0).
    - `curvature_distance`: A0 [m], ball bearings only (unloaded curvature-centre distance).
    - `orientation`: +1 if the bearing carries +z thrust, -1 if mounted the other way round
      (static). A -1 bearing is the +1 bearing seen through the mirror z → -z:
      ``F(d) = T F₊(T d)``, ``T = diag(1, 1, -1, -1, -1)``.
    """

    n_elements: int = eqx.field(static=True)
    pitch_radius: Float[Array, ""] = eqx.field(converter=_arr)
    contact_angle: Float[Array, ""] = eqx.field(converter=_arr)
    stiffness_constant: Float[Array, ""] = eqx.field(converter=_arr)
    kind: str = eqx.field(static=True, default="roller")
    element_radius: Float[Array, ""] = eqx.field(converter=_arr, default=0.01)
    radial_clearance: Float[Array, ""] = eqx.field(converter=_arr, default=0.0)
    curvature_distance: Float[Array, ""] = eqx.field(converter=_arr, default=1e-3)
    orientation: int = eqx.field(static=True, default=1)

    def __check_init__(self):
        w = "RollingBearing"
        if (
            isinstance(self.n_elements, bool)
            or not isinstance(self.n_elements, (int, np.integer))
            or self.n_elements < 3
        ):
            raise ValueError(f"`{w}(n_elements=...)` got {self.n_elements!r}; expected an integer >= 3.")
        if self.kind not in EXPONENT:
            raise ValueError(f"`{w}(kind=...)` got {self.kind!r}; expected 'roller' or 'ball'.")
        if self.orientation not in (1, -1):
            raise ValueError(f"`{w}(orientation=...)` got {self.orientation!r}; expected +1 or -1.")
        check_positive(w, "pitch_radius", self.pitch_radius)
        check_array(
            w, "contact_angle", self.contact_angle, lambda a: (a > 0) & (a < np.pi / 2), "an angle in (0, π/2) rad"
        )
        check_positive(w, "stiffness_constant", self.stiffness_constant)
        check_positive(w, "element_radius", self.element_radius)
        check_nonnegative(w, "radial_clearance", self.radial_clearance)
        check_positive(w, "curvature_distance", self.curvature_distance)

    @classmethod
    def tapered_roller(
        cls,
        n_rollers,
        pitch_radius,
        contact_angle,
        roller_length,
        *,
        length_factor=1.0,
        stiffness_constant=None,
        **kwargs,
    ) -> "RollingBearing":
        """Tapered (or cylindrical) roller bearing with ISO/TS 16281 ``K_n`` from the roller length.

        `roller_length` [m]; `length_factor` scales it to an effective length ``L_we`` (crowning,
        edge relief); `stiffness_constant` [N/m^{10/9}] overrides both.
        """
        check_positive("RollingBearing.tapered_roller", "roller_length", roller_length)
        check_positive("RollingBearing.tapered_roller", "length_factor", length_factor)
        if stiffness_constant is None:
            stiffness_constant = iso_line_contact_constant(_arr(roller_length) * length_factor)
        return cls(n_rollers, pitch_radius, contact_angle, stiffness_constant, kind="roller", **kwargs)

    @property
    def exponent(self) -> float:
        return EXPONENT[self.kind]

    def cage_speed_ratio(self):
        """``½ (1 - (r_b/r_p) cos α0)``: cage (orbit) speed per unit shaft speed (eq 5.9)."""
        return 0.5 * (1 - self.element_radius / self.pitch_radius * jnp.cos(self.contact_angle))

    def orbit_angles(self, cage_angle=0.0):
        """Orbit angles ``ψ_s = cage_angle + 2π(s-1)/Z`` [rad], ``s = 1..Z``."""
        z = self.n_elements
        return _arr(cage_angle) + 2 * jnp.pi * jnp.arange(z) / z

    def orbit_angles_at(self, t, shaft_speed):
        """Eq 5.9: orbit angles at time `t` [s] for the shaft speed `shaft_speed` Ω_z [rad/s]."""
        return self.orbit_angles(self.cage_speed_ratio() * shaft_speed * t)

    def roller_pass_period(self, shaft_speed):
        """Time for the cage to advance one element pitch 2π/Z [s]."""
        return 2 * jnp.pi / (self.n_elements * self.cage_speed_ratio() * shaft_speed)

    def _mirror(self):
        o = float(self.orientation)
        return jnp.array([1.0, 1.0, o, o, o])

    def _approach(self, d, psi):
        """Normal approaches δ_j and contact angles α_j of every element."""
        dx, dy, dz, bx, by = d
        a0, rp = self.contact_angle, self.pitch_radius
        dr = dx * jnp.cos(psi) + dy * jnp.sin(psi) - self.radial_clearance
        dzj = dz + rp * (bx * jnp.sin(psi) - by * jnp.cos(psi))
        if self.kind == "roller":
            return dr * jnp.cos(a0) + dzj * jnp.sin(a0), jnp.broadcast_to(a0, psi.shape)
        A0 = self.curvature_distance
        u, v = A0 * jnp.cos(a0) + dr, A0 * jnp.sin(a0) + dzj
        return jnp.sqrt(u**2 + v**2) - A0, jnp.arctan2(v, u)

    def element_loads(self, d, cage_angle=0.0):
        """Hertzian element loads ``Q_j = K_n max(δ_j, 0)^n`` [N] and contact angles α_j."""
        d = jnp.asarray(d, float) * self._mirror()
        delta, alpha = self._approach(d, self.orbit_angles(cage_angle))
        pos = jnp.where(delta > 0, delta, 0.0)
        # (safe power: zero load and zero slope for unloaded elements, exact gradients elsewhere)
        q = self.stiffness_constant * jnp.where(delta > 0, pos, 1.0) ** self.exponent
        return jnp.where(delta > 0, q, 0.0), alpha

    def load(self, d, cage_angle=0.0):
        """Load vector ``[Fx, Fy, Fz, Mx, My]`` [N, N m] at mean displacement `d` (5,)."""
        psi = self.orbit_angles(cage_angle)
        q, alpha = self.element_loads(d, cage_angle)
        ca, sa = jnp.cos(alpha), jnp.sin(alpha)
        rp = self.pitch_radius
        f = jnp.stack(
            [
                jnp.sum(q * ca * jnp.cos(psi)),
                jnp.sum(q * ca * jnp.sin(psi)),
                jnp.sum(q * sa),
                jnp.sum(rp * q * sa * jnp.sin(psi)),
                -jnp.sum(rp * q * sa * jnp.cos(psi)),
            ]
        )
        return f * self._mirror()

    def potential(self, d, cage_angle=0.0):
        """Elastic energy ``Σ K_n δ_j^{n+1}/(n+1)`` [J]; ``load = ∇ potential``."""
        d = jnp.asarray(d, float) * self._mirror()
        delta, _ = self._approach(d, self.orbit_angles(cage_angle))
        pos = jnp.where(delta > 0, delta, 0.0)
        n = self.exponent
        return jnp.sum(self.stiffness_constant * pos ** (n + 1) / (n + 1))

    def stiffness(self, d, cage_angle=0.0):
        """The 5x5 bearing stiffness ``∂F/∂d`` (eqs 5.7-5.8), by `jax.jacfwd`."""
        return jax.jacfwd(self.load)(jnp.asarray(d, float), cage_angle)

    def stiffness_6x6(self, d, cage_angle=0.0):
        """The 5x5 stiffness embedded in 6x6 ``[x, y, z, θx, θy, θz]`` with a zero spin row/column."""
        return jnp.zeros((6, 6)).at[:5, :5].set(self.stiffness(d, cage_angle))

    def stiffness_over_pass(self, d, n_samples: int = 31, passes: float = 1.0):
        """Cage angles over `passes` element pitches and the 5x5 stiffness at each (fixed `d`)."""
        phi = jnp.linspace(0.0, passes * 2 * jnp.pi / self.n_elements, n_samples)
        return phi, jax.vmap(lambda p: self.stiffness(d, p))(phi)

    def axial_displacement(self, axial_load):
        """Closed-form δz under a pure axial load (all elements equally loaded; roller law)."""
        n, z = self.exponent, self.n_elements
        q = _arr(axial_load) / (z * jnp.sin(self.contact_angle))
        return (q / self.stiffness_constant) ** (1 / n) / jnp.sin(self.contact_angle) + self.radial_clearance / jnp.tan(
            self.contact_angle
        )

    def operating_point(self, axial_preload, radial_load=0.0, tilt=(0.0, 0.0), *, cage_angle=0.0, n_iter: int = 30):
        """Mean displacement `d` (5,) with ``[Fx, Fy, Fz](d) = [Fr, 0, Fa]`` at the given tilt.

        `axial_preload` Fa > 0 [N] in the bearing's thrust direction, `radial_load` Fr [N] along
        +x, `tilt` ``(βx, βy)`` [rad] held fixed. The tilts are not solved for: with a fixed
        contact angle every element load passes through the bearing's pressure centre, so
        ``Mx = r_p tan α0 · Fy`` and ``My = -r_p tan α0 · Fx`` identically and the 5x5 stiffness of
        a single roller bearing has rank 3 (tested); its tilt is set by the shaft (a second
        bearing). Damped Newton (step halved while the residual grows), jitted, fixed
        iteration count, from the pure-axial closed form. Returns ``(d, relative_residual)``.
        """
        check_positive("RollingBearing.operating_point", "axial_preload", axial_preload)
        o = float(self.orientation)
        target = jnp.stack([_arr(radial_load), 0.0 * _arr(radial_load), o * _arr(axial_preload)])
        tilt = jnp.stack([_arr(tilt[0]), _arr(tilt[1])])
        return _newton(self, target, tilt, _arr(cage_angle), n_iter)


@eqx.filter_jit
def _newton(bearing, target, tilt, cage_angle, n_iter):
    o = float(bearing.orientation)
    d0 = jnp.stack([0.0, 0.0, o * bearing.axial_displacement(jnp.abs(target[2]))])
    full = lambda t: jnp.concatenate([t, tilt])
    res = lambda t: bearing.load(full(t), cage_angle)[:3] - target

    def body(_, t):
        r = res(t)
        step = _linalg.solve(jax.jacfwd(res)(t), -r)

        def shrink(carry):
            s, _ = carry
            return s * 0.5, jnp.linalg.norm(res(t + 0.5 * s * step))

        def cond(carry):
            s, nr = carry
            return (nr > jnp.linalg.norm(r)) & (s > 1e-6)

        s, _ = jax.lax.while_loop(cond, shrink, (1.0, jnp.linalg.norm(res(t + step))))
        return t + s * step

    t = jax.lax.fori_loop(0, n_iter, body, d0)
    return full(t), jnp.linalg.norm(res(t)) / jnp.linalg.norm(target)


TABLE_5_1_BEARINGS = {
    1: dict(n_rollers=17, pitch_radius=0.055, contact_angle=0.237, axial_load=2500.0, roller_length=0.04),
    2: dict(n_rollers=21, pitch_radius=0.049, contact_angle=0.32, axial_load=2500.0, roller_length=0.023),
    3: dict(n_rollers=20, pitch_radius=0.061, contact_angle=0.262, axial_load=20000.0, roller_length=0.027),
    4: dict(n_rollers=26, pitch_radius=0.054, contact_angle=0.288, axial_load=20000.0, roller_length=0.02),
}
"""Table 5.1 (c), (d). Table 6.1 differs only in the contact angles of #3, #4: 0.26, 0.29 rad."""

TABLE_6_1_CONTACT_ANGLES = {3: 0.26, 4: 0.29}

DEFAULT_ROLLER_RADIUS_RATIO = 0.12
"""Roller radius over pitch radius, r_b/r_p (not given by the text; only eq 5.9's cage speed uses it)."""


def table_bearing(
    number: int, table: str = "5.1", *, orientation: int = 1, length_factor=1.0, **kwargs
) -> RollingBearing:
    """Bearing `number` (1-4) of Table 5.1 or 6.1 as a tapered roller bearing (ISO/TS 16281 K_n)."""
    if number not in TABLE_5_1_BEARINGS:
        raise ValueError(f"`table_bearing(number=...)` got {number!r}; expected 1, 2, 3 or 4.")
    if table not in ("5.1", "6.1", "7.2"):
        raise ValueError(f"`table_bearing(table=...)` got {table!r}; expected '5.1', '6.1' or '7.2'.")
    p = dict(TABLE_5_1_BEARINGS[number])
    if table != "5.1" and number in TABLE_6_1_CONTACT_ANGLES:
        p["contact_angle"] = TABLE_6_1_CONTACT_ANGLES[number]
    kwargs.setdefault("element_radius", DEFAULT_ROLLER_RADIUS_RATIO * p["pitch_radius"])
    return RollingBearing.tapered_roller(
        p["n_rollers"],
        p["pitch_radius"],
        p["contact_angle"],
        p["roller_length"],
        length_factor=length_factor,
        orientation=orientation,
        **kwargs,
    )


def kxx_over_angle(bearing: RollingBearing, axial_load, radial_load=0.0, angle_max_deg=30.0, n_samples: int = 61):
    """k_xx [N/m] over cage angles 0..`angle_max_deg` at the operating point (Fig 5.6's axes).

    Returns ``(angles_deg, kxx, d)``; the displacement `d` is solved once at cage angle 0 and
    held (the text's assumption: load variation negligible, only the orbit changes).
    """
    d, _ = bearing.operating_point(axial_load, radial_load)
    phi = jnp.linspace(0.0, jnp.deg2rad(angle_max_deg), n_samples)
    return np.rad2deg(np.asarray(phi)), np.asarray(_kxx(bearing, d, phi)), d


@eqx.filter_jit
def _kxx(bearing, d, phi):
    return jax.vmap(lambda p: bearing.stiffness(d, p)[0, 0])(phi)


def calibrate_to_band(
    number: int = 1,
    k_min=2510e6,
    k_max=2550e6,
    *,
    angle_max_deg=30.0,
    radial_bracket=(1.0, 2.2),
    n_bisect: int = 40,
    table: str = "5.1",
):
    """Radial load and effective roller length that put k_xx of bearing `number` in ``[k_min, k_max]``.

    The text gives only the axial preload, the roller length and the band of Fig 5.6; the
    ISO/TS 16281 constant with axial preload alone gives a constant k_xx (see the study). A
    band needs a partly unloaded (or nearly unloaded) roller set, i.e. a radial load. With a
    pure power law and no clearance the ratio ``(max - min)/max`` depends only on ``Fr/Fa``
    and the stiffness scales as ``K_n^{1/n}``: bisect ``Fr/Fa`` in `radial_bracket` (the
    branch where the first roller is about to unload) for the ratio, then scale the
    effective length, ``L_we ∝ K_n^{9/8}``. Returns
    ``dict(radial_to_axial=..., length_factor=...)``.
    """
    p = TABLE_5_1_BEARINGS[number]
    b = table_bearing(number, table)
    fa = p["axial_load"]
    target = (k_max - k_min) / k_max

    def ratio(r):
        _, k, _ = kxx_over_angle(b, fa, r * fa, angle_max_deg)
        return (k.max() - k.min()) / k.max(), k.max()

    lo, hi = radial_bracket
    for _ in range(n_bisect):
        mid = 0.5 * (lo + hi)
        if ratio(mid)[0] < target:
            lo = mid
        else:
            hi = mid
    r = 0.5 * (lo + hi)
    kmax = ratio(r)[1]
    n = EXPONENT["roller"]
    return dict(radial_to_axial=float(r), length_factor=float((k_max / kmax) ** (n * 9 / 8)))
