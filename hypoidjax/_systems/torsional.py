"""The dimensionless torsional hypoid (right-angle) gear pair of chapter 3 (eq 3.31a).

With ``x̃ = (δ - e)/b`` the dynamic transmission error relative to the unloaded TE, over half
the backlash ``b``, in time ``t̃ = ωn t`` and mesh frequency ``Ω = ω/ωn``:

$$\\tilde x'' + 2\\zeta\\, c(\\tilde x) g(\\tilde x) \\tilde x' + \\frac{k(\\tilde x) g(\\tilde x)}{1+\\eta}
\\tilde f(\\tilde x) = \\tilde T_p \\lambda_p(\\tilde x) + \\tilde T_g \\lambda_g(\\tilde x) - \\tilde e''$$

Every parameter series is a periodic function of the mesh phase ``Ω t̃`` with its own drive
(``_d``) and coast (``_c``) value; see ``../shared/design/equations.md`` §1.
"""

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .._fourier import FourierSeries, basis, derivative_matrix
from .._host import array_module, float_array, host_item
from .._physics import backlash as backlash
from .._system import AbstractSystem
from .._validation import check_finite, check_nonnegative, check_positive


_arr = float_array


def _series(x) -> FourierSeries:
    if isinstance(x, FourierSeries):
        return x
    x = jnp.atleast_1d(jnp.asarray(x, float))
    return FourierSeries(x)


class DimensionalScales(eqx.Module):
    """Scales that map the dimensionless model back to physical units.

    - `omega_n`: linear natural frequency ``sqrt(kd1/med1)`` [rad/s].
    - `backlash`: half backlash ``b`` [m].
    """

    omega_n: Float[Array, ""] = eqx.field(converter=_arr)
    backlash: Float[Array, ""] = eqx.field(converter=_arr)

    def omega_to_hz(self, omega):
        """Dimensionless mesh frequency Ω → mesh frequency [Hz] (NumPy for concrete values)."""
        xp = array_module(omega, self.omega_n)
        return xp.asarray(omega, float) * xp.asarray(self.omega_n) / (2 * np.pi)

    def hz_to_omega(self, hz):
        """Mesh frequency [Hz] → Ω (NumPy for concrete values)."""
        xp = array_module(hz, self.omega_n)
        return 2 * np.pi * xp.asarray(hz, float) / xp.asarray(self.omega_n)

    def x_to_um(self, x):
        """Dimensionless displacement x̃ → dynamic transmission error [µm]."""
        return x * self.backlash * 1e6

    def um_to_x(self, um):
        return um * 1e-6 / self.backlash

    def time_to_seconds(self, t):
        return t / self.omega_n


class TorsionalGearPair(AbstractSystem):
    """Dimensionless asymmetric, time-varying, backlash-nonlinear gear pair (eq 3.31a), 1 DOF.

    **Arguments** (all dimensionless; series are [`hypoidjax.FourierSeries`][] in the mesh
    phase ``Ω t̃``, any number of harmonics, or coefficient arrays ``[mean, cos 1, sin 1, ...]``):

    - `Tp`: pinion torque T̃p (eq 3.31d). `Tg`: gear torque T̃g; default ``η T̃p``.
    - `zeta`: damping ratio parameter ζ (3.31b), ≥ 0. `eta`: inertia/radius ratio η (3.31c), > 0.
    - `k_d`, `k_c`: mesh stiffness normalised by its own mean (drive, coast).
    - `c_d`, `c_c`: mesh damping normalised by its own mean.
    - `lam_pd`, `lam_pc`, `lam_gd`, `lam_gc`: directional rotation radii normalised by their means.
    - `rk`, `rda`, `rp`, `rg`: coast/drive ratios of the means of k, c, λp, λg.
    - `te`: unloaded transmission error ẽ = e/b.
    - `side_switch`: k, c, λp, λg take drive values for ``x̃ >= side_switch``, coast values
      below (the text's convention: -1, eqs 3.31f-m).
    - `g_switch`: g takes its drive value for ``x̃ >= g_switch`` (the text: 0, eq 3.18b).
    - `switch_width`: 0 (default, the text's sharp switch) or a width w > 0 over which the
      drive/coast blend ``H = (1 + tanh((x̃ - s)/w))/2`` replaces the step at each switch point.
      Where asymmetric radii or damping make the vector field jump at a switch, the sampled
      (AFT) residual is discontinuous in the coefficients and Newton stalls at a residual of
      about (jump)/n; a small width (0.01-0.05) restores a smooth residual. Its effect is
      quantified in ``studies/ch3_switch_points.py``.
    - `scales`: optional [`hypoidjax.DimensionalScales`][] for conversion to Hz and µm.

    The state is ``q = [x̃]``; half the backlash is 1 by construction.
    """

    Tp: Float[Array, ""] = eqx.field(converter=_arr)
    zeta: Float[Array, ""] = eqx.field(converter=_arr)
    eta: Float[Array, ""] = eqx.field(converter=_arr)
    k_d: FourierSeries = eqx.field(converter=_series)
    k_c: FourierSeries = eqx.field(converter=_series)
    c_d: FourierSeries = eqx.field(converter=_series)
    c_c: FourierSeries = eqx.field(converter=_series)
    lam_pd: FourierSeries = eqx.field(converter=_series)
    lam_pc: FourierSeries = eqx.field(converter=_series)
    lam_gd: FourierSeries = eqx.field(converter=_series)
    lam_gc: FourierSeries = eqx.field(converter=_series)
    te: FourierSeries = eqx.field(converter=_series)
    rk: Float[Array, ""] = eqx.field(converter=_arr, default=1.0)
    rda: Float[Array, ""] = eqx.field(converter=_arr, default=1.0)
    rp: Float[Array, ""] = eqx.field(converter=_arr, default=1.0)
    rg: Float[Array, ""] = eqx.field(converter=_arr, default=1.0)
    Tg: Float[Array, ""] | None = eqx.field(default=None)
    side_switch: Float[Array, ""] = eqx.field(converter=_arr, default=-1.0)
    g_switch: Float[Array, ""] = eqx.field(converter=_arr, default=0.0)
    switch_width: Float[Array, ""] = eqx.field(converter=_arr, default=0.0)
    scales: DimensionalScales | None = None

    def __post_init__(self):
        if self.Tg is None:
            self.Tg = self.eta * self.Tp
        else:
            self.Tg = jnp.asarray(self.Tg, float)

    def __check_init__(self):
        w = "TorsionalGearPair"
        check_finite(w, "Tp", self.Tp)
        check_finite(w, "Tg", self.Tg)
        check_nonnegative(w, "zeta", self.zeta)
        check_positive(w, "eta", self.eta)
        for name in ("rk", "rda", "rp", "rg"):
            check_positive(w, name, getattr(self, name))
        for name in ("k_d", "k_c", "lam_pd", "lam_pc", "lam_gd", "lam_gc"):
            check_positive(w, f"{name}[0] (mean)", host_item(getattr(self, name).coeffs))
        for name in ("c_d", "c_c"):
            check_nonnegative(w, f"{name}[0] (mean)", host_item(getattr(self, name).coeffs))
        check_finite(w, "side_switch", self.side_switch)
        check_finite(w, "g_switch", self.g_switch)
        check_nonnegative(w, "switch_width", self.switch_width)

    @property
    def ndof(self) -> int:
        return 1

    def mass_matrix(self):
        return jnp.ones((1, 1))

    def reference_state(self):
        """Static deflection on the drive flank with mean parameters: ``1 + (T̃p + T̃g)(1+η)/(k g)``."""
        g = self.lam_pd.mean**2 + self.eta * self.lam_gd.mean**2
        load = self.Tp * self.lam_pd.mean + self.Tg * self.lam_gd.mean
        return jnp.atleast_1d(1.0 + load * (1 + self.eta) / (self.k_d.mean * g))

    def _drive_weights(self, x):
        """``(H_side, H_g)``: 1 on the drive side of `side_switch` and of `g_switch`, 0 on the
        coast side (blended over `switch_width`)."""
        w = self.switch_width
        d = x - jnp.stack([self.side_switch, self.g_switch])
        sharp = jnp.where(d >= 0, 1.0, 0.0)
        smooth = 0.5 * (1 + jnp.tanh(d / jnp.where(w > 0, w, 1.0)))
        return jnp.where(w > 0, smooth, sharp)

    def switch_functions(self, t, q, omega):
        """Contact changes ``x̃ = ±1`` (kinks) and the side switches (jumps if asymmetric)."""
        del t, omega  # the transmission error enters as a force, not in x̃
        x = q[0]
        return jnp.stack([x - 1.0, x + 1.0, x - self.side_switch, x - self.g_switch])

    def variational_model(self) -> "TorsionalGearPair":
        """The sharp-switch model: Floquet of a blended model uses the exact jumps."""
        return eqx.tree_at(lambda p: p.switch_width, self, jnp.zeros(()))

    def _series_matrix(self):
        """Coefficients ``(9, 2A+1)`` of the series `force` reads, zero-padded to the most
        harmonics A of any: the drive values ``k_d, c_d, λpd, λgd``, the coast values
        ``r_k k_c, r_da c_c, r_p λpc, r_g λgc`` and ``d²ẽ/dφ²``."""
        d2 = np.linalg.matrix_power(derivative_matrix(self.te.n_harmonics), 2)
        rows = [s.coeffs for s in (self.k_d, self.c_d, self.lam_pd, self.lam_gd)]
        coast = ((self.rk, self.k_c), (self.rda, self.c_c), (self.rp, self.lam_pc), (self.rg, self.lam_gc))
        rows += [r * s.coeffs for r, s in coast]
        rows.append(jnp.asarray(d2) @ self.te.coeffs)
        width = max(r.shape[0] for r in rows)
        return jnp.stack([jnp.pad(r, (0, width - r.shape[0])) for r in rows])

    def _series_values(self, phase):
        """Every row of `_series_matrix` at `phase`: one basis and one product. (Evaluated one by
        one, a basis each, and blended as scalars in `_switched`, they made the continuation
        program with Floquet 4722 StableHLO operations instead of 4402: the force is traced
        about eight times there.)"""
        c = self._series_matrix()
        return c @ basis(jnp.asarray(phase, float), (c.shape[1] - 1) // 2)

    def _switched(self, s, x):
        """``[k, c, λp, λg, g]`` at displacement `x` from the series values `s`: one blend of
        the drive and coast vectors (drive for ``x̃ >= side_switch``, and for g ``x̃ >= g_switch``)."""
        drive, coast = s[:4], s[4:8]
        g = lambda v: v[2] ** 2 + self.eta * v[3] ** 2  # eq 3.18b
        drive = jnp.concatenate([drive, g(drive)[None]])
        coast = jnp.concatenate([coast, g(coast)[None]])
        h = self._drive_weights(x)
        return coast + h[jnp.array([0, 0, 0, 0, 1])] * (drive - coast)

    def parameters(self, t, x, omega):
        """The switched parameters ``(k, c, λp, λg, g)`` at time t̃ and displacement x̃."""
        return tuple(self._switched(self._series_values(omega * t), x))

    def force(self, t, q, v, omega):
        x, xd = q[0], v[0]
        s = self._series_values(omega * t)
        k, c, lp, lg, g = self._switched(s, x)
        te2 = s[8]
        restoring = k * g * backlash(x) / (1 + self.eta)
        damping = 2 * self.zeta * c * g * xd
        excitation = self.Tp * lp + self.Tg * lg - omega**2 * te2
        return jnp.stack([excitation - damping - restoring])

    @classmethod
    def from_physical(
        cls,
        *,
        Ip,
        Ig,
        lam_pd,
        lam_gd,
        k_d,
        c_d,
        Tp,
        backlash,
        lam_pc=None,
        lam_gc=None,
        k_c=None,
        c_c=None,
        te=0.0,
        Tg=None,
        **kwargs,
    ) -> "TorsionalGearPair":
        """Build the dimensionless model from physical parameters (eqs 3.19-3.31).

        **Arguments:**

        - `Ip`, `Ig`: pinion and gear torsional inertia [kg m²].
        - `lam_pd`, `lam_gd` (`lam_pc`, `lam_gc`): directional rotation radii [m], drive
          (coast) flank: a number or a [`hypoidjax.FourierSeries`][] in the mesh phase.
        - `k_d` (`k_c`) [N/m], `c_d` (`c_c`) [N s/m]: mesh stiffness and damping series.
        - `Tp`: pinion torque [N m]; `Tg`: gear torque [N m], default ``(λgd1/λpd1) Tp``.
        - `backlash`: half backlash b [m] (total backlash 2b).
        - `te`: unloaded transmission error [m] (series).
        - remaining keyword arguments (`side_switch`, `g_switch`) pass through.

        Coast-side series default to the drive-side ones. Returns a model whose `scales`
        hold ``ωn = sqrt(kd1/med1)`` [rad/s] and b [m].
        """
        w = "TorsionalGearPair.from_physical"
        check_positive(w, "Ip", Ip)
        check_positive(w, "Ig", Ig)
        check_positive(w, "backlash", backlash)
        lam_pd, lam_gd, k_d, c_d = map(_series, (lam_pd, lam_gd, k_d, c_d))
        lam_pc = lam_pd if lam_pc is None else _series(lam_pc)
        lam_gc = lam_gd if lam_gc is None else _series(lam_gc)
        k_c = k_d if k_c is None else _series(k_c)
        c_c = c_d if c_c is None else _series(c_c)
        te = _series(te)
        for name, s in (("lam_pd", lam_pd), ("lam_gd", lam_gd), ("k_d", k_d)):
            check_positive(w, f"{name} (mean)", s.mean)
        check_positive(w, "c_d (mean)", c_d.mean)
        lpd1, lgd1, kd1, cd1 = lam_pd.mean, lam_gd.mean, k_d.mean, c_d.mean
        me1 = 1.0 / (lpd1**2 / Ip + lgd1**2 / Ig)
        omega_n = jnp.sqrt(kd1 / me1)
        zeta = cd1 * lpd1**2 / (2 * Ip * omega_n)
        eta = Ip * lgd1**2 / (Ig * lpd1**2)
        if Tg is None:
            Tg = (lgd1 / lpd1) * Tp
        Tp_t = lpd1 * Tp / (backlash * omega_n**2 * Ip)
        Tg_t = lgd1 * Tg / (backlash * omega_n**2 * Ig)
        return cls(
            Tp=Tp_t,
            Tg=Tg_t,
            zeta=zeta,
            eta=eta,
            k_d=k_d.normalised(),
            k_c=k_c.normalised(),
            c_d=c_d.normalised(),
            c_c=c_c.normalised(),
            lam_pd=lam_pd.normalised(),
            lam_pc=lam_pc.normalised(),
            lam_gd=lam_gd.normalised(),
            lam_gc=lam_gc.normalised(),
            rk=k_c.mean / kd1,
            rda=c_c.mean / cd1,
            rp=lam_pc.mean / lpd1,
            rg=lam_gc.mean / lgd1,
            te=te.scaled(1.0 / backlash),
            scales=DimensionalScales(omega_n, backlash),
            **kwargs,
        )

    def to_dict(self) -> dict:
        """All parameters as plain Python numbers and lists (for run.json / TOML configs)."""
        out = {}
        for name in ("Tp", "Tg", "zeta", "eta", "rk", "rda", "rp", "rg", "side_switch", "g_switch", "switch_width"):
            out[name] = float(getattr(self, name))
        for name in ("k_d", "k_c", "c_d", "c_c", "lam_pd", "lam_pc", "lam_gd", "lam_gc", "te"):
            out[name] = np.asarray(getattr(self, name).coeffs, float).tolist()
        if self.scales is not None:
            out["omega_n"] = float(self.scales.omega_n)
            out["backlash"] = float(self.scales.backlash)
        return out
