"""The elastic housing as components of a driveline assembly (sections 6.4-6.5).

Three component types join a housing to the geared rotor of an [`hypoidjax.Assembly`][]:

- [`hypoidjax.HousingComponent`][]: the housing's own mass, damping and stiffness on its
  coordinates, either **physical** (eq 6.24, e.g. the Table 6.2 model) or **modal**
  (``x₂ = Φm q``, eqs 6.25-6.26: identity mass, ``diag(2ζω)``, ``diag(ω²)`` of a truncated mode
  set). Its `output` matrix maps the local coordinates to the physical housing responses
  (measured points, mass blocks), for displacements and accelerations.
- [`hypoidjax.HousingMount`][]: a body's shaft-bearing support (the 6x6 condensed support
  matrix of eq 5.6) acting on the *relative* displacement of the body and the bearing seat
  of the housing, instead of the body's displacement against ground:

  $$Q = -D^T K_s D\\,x - D^T C_s D\\,\\dot x,\\qquad D = [I_6,\\; -P],$$

  local coordinates ``[q_body (6), x_h (n_h)]``. ``P`` (6 × n_h) gives the bearing seat's
  six rigid-body coordinates, in the body's frame, per housing coordinate: rows of the
  physical housing coordinates (direct coupling, eq 6.24), or rows of the modified shapes
  ``Φm`` (the rigid-body interpolation of eqs 6.18-6.21) for a modal housing, which makes the
  assembled matrices exactly ``Tᵀ (direct coupling) T`` of eq 6.26. The spin row and column
  of ``K_s`` are zero, so the housing's rotation about the shaft axis is not coupled. The
  bearing reactions of the support are reported on the relative displacement.
- [`hypoidjax.HousingExcitation`][]: a force of amplitude `amplitude` [N] on one housing
  point and direction, ``F cos(ρ ω t + φ)`` with ``ρ`` = `ratio` times the mesh frequency
  ω. When ``ρ = p/q`` (coprime) the response to mesh and external excitation is periodic
  with period ``q·2π/ω``: harmonic balance with sub-harmonic order ``q`` (the text's 360 Hz
  on a 300 Hz mesh is ``ρ = 6/5``).

Accelerations are not a function of the state alone: [`hypoidjax.housing_accelerations`][]
evaluates them from the assembly's equations of motion at one instant, and
[`hypoidjax.housing_acceleration_harmonics`][] from harmonic-balance coefficients.
"""

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .._systems.assembly import AbstractComponent, Assembly
from .._validation import check_finite, check_nonnegative, check_positive
from .housing import HousingSubstructure
from .supports import Support, _reaction_dict, bearing_reactions


_arr = lambda a: jnp.asarray(a, float)


def _shape_error(where, name, got, expected):
    return ValueError(f"`{where}({name}=...)` got shape {got}; expected {expected}.")


class HousingComponent(AbstractComponent):
    """A linear housing on its own coordinates (physical or modal).

    **Arguments:**

    - `M`, `C`, `K`: ``(n, n)`` local mass [kg], damping [N s/m] and stiffness [N/m] matrices
      (physical coordinates, or modal: ``I``, ``diag(2ζω)``, ``diag(ω²)``).
    - `output`: ``(n_out, n)`` map from the local coordinates to the physical housing responses
      that are reported (points × directions or mass blocks) [m per local unit].
    - `output_names`: one name per output row (static).
    - `is_modal`: static; whether the coordinates are modal (for the choice of internal units).

    Build with [`HousingComponent.physical`][] or [`HousingComponent.modal`][].
    """

    M: Float[Array, "n n"] = eqx.field(converter=_arr)
    C: Float[Array, "n n"] = eqx.field(converter=_arr)
    K: Float[Array, "n n"] = eqx.field(converter=_arr)
    output: Float[Array, "n_out n"] = eqx.field(converter=_arr)
    output_names: tuple[str, ...] = eqx.field(static=True)
    is_modal: bool = eqx.field(static=True, default=False)

    def __check_init__(self):
        w = "HousingComponent"
        n = self.M.shape[0] if self.M.ndim == 2 else -1
        for name in ("M", "C", "K"):
            if getattr(self, name).shape != (n, n):
                raise _shape_error(w, name, getattr(self, name).shape, f"({n}, {n}) like M")
            check_finite(w, name, getattr(self, name))
        if self.output.ndim != 2 or self.output.shape[1] != n:
            raise _shape_error(w, "output", self.output.shape, f"(n_out, {n})")
        if len(self.output_names) != self.output.shape[0]:
            raise ValueError(
                f"`{w}(output_names=...)` got {len(self.output_names)} names; expected {self.output.shape[0]}."
            )

    @classmethod
    def physical(cls, M, C, K, output=None, output_names=None) -> "HousingComponent":
        """Physical coordinates (direct coupling, eq 6.24); `output` defaults to the identity."""
        n = _arr(M).shape[0]
        out = jnp.eye(n) if output is None else _arr(output)
        names = tuple(f"x{i + 1}" for i in range(out.shape[0])) if output_names is None else tuple(output_names)
        return cls(M, C, K, out, names, False)

    @classmethod
    def modal(cls, housing: HousingSubstructure, output=None, output_names=None) -> "HousingComponent":
        """Modal coordinates of a (truncated) [`hypoidjax.HousingSubstructure`][] (eqs 6.25-6.26).

        `output` ``(n_out, n_modes)`` defaults to `housing.shapes` (the housing DOFs).
        """
        m, c, k = housing.modal_matrices()
        out = housing.shapes if output is None else _arr(output)
        names = tuple(f"x{i + 1}" for i in range(out.shape[0])) if output_names is None else tuple(output_names)
        return cls(m, c, k, out, names, True)

    @property
    def ndof_local(self) -> int:
        return self.M.shape[0]

    def mass(self):
        return self.M

    def damping(self):
        return self.C

    def stiffness(self):
        return self.K

    def response(self, q):
        """Physical responses ``output @ q`` (any leading axes on `q`)."""
        return q @ self.output.T


def modal_substructure(M, C, K, rtol: float = 1e-8) -> HousingSubstructure:
    """All normal modes of a physical housing ``(M, C, K)`` as a [`hypoidjax.HousingSubstructure`][].

    Mass-normalised shapes of ``K φ = ω² M φ`` (ascending ω), modal damping ratios from the
    diagonal of ``Φᵀ C Φ``; the damping must be classical (off-diagonal terms below `rtol` of
    the diagonal), otherwise a ValueError.
    """
    import scipy.linalg

    m, c, k = (np.asarray(a, float) for a in (M, C, K))
    w2, phi = scipy.linalg.eigh(k, m)
    if np.any(w2 <= 0):
        raise ValueError(f"`modal_substructure(K=...)` has eigenvalues {w2[w2 <= 0]}; expected a grounded housing.")
    cm = phi.T @ c @ phi
    off = np.abs(cm - np.diag(np.diag(cm))).max()
    if off > rtol * np.abs(np.diag(cm)).max():
        raise ValueError(
            f"`modal_substructure(C=...)` is not classical damping (off-diagonal modal damping {off:.3g}); "
            "expected C diagonal in the undamped modes."
        )
    w = np.sqrt(w2)
    phi = phi * np.sign(phi[np.argmax(np.abs(phi), axis=0), np.arange(phi.shape[1])])
    return HousingSubstructure(w, np.diag(cm) / (2 * w), phi)


class HousingMount(AbstractComponent):
    """A body's support acting between the body and its bearing seat in the housing.

    **Arguments:**

    - `support`: the body's time-invariant [`hypoidjax.Support`][] (6x6 matrix, damping, bearing
      recovery for the reactions).
    - `seat`: ``P`` ``(6, n_h)``: the seat's rigid-body displacement ``[x, y, z, θx, θy, θz]``
      in the body's frame per housing coordinate [m or rad per housing unit].

    Local coordinates ``[q_body (6), x_h (n_h)]``; see the module docstring.
    """

    support: Support
    seat: Float[Array, "6 nh"] = eqx.field(converter=_arr)

    def __check_init__(self):
        if not isinstance(self.support, Support):
            raise ValueError(
                f"`HousingMount(support=...)` got {type(self.support).__name__}; expected a time-invariant Support."
            )
        if self.seat.ndim != 2 or self.seat.shape[0] != 6:
            raise _shape_error("HousingMount", "seat", self.seat.shape, "(6, n_housing)")
        check_finite("HousingMount", "seat", self.seat)

    @property
    def n_housing(self) -> int:
        return self.seat.shape[1]

    @property
    def ndof_local(self) -> int:
        return 6 + self.n_housing

    def incidence(self):
        """``D = [I₆, -P]``: relative displacement of the body against its seat."""
        return jnp.concatenate([jnp.eye(6), -self.seat], axis=1)

    def stiffness(self):
        d = self.incidence()
        return d.T @ self.support.matrix @ d

    def damping(self):
        d = self.incidence()
        return d.T @ self.support.damping_matrix @ d

    def relative(self, q):
        """Body displacement relative to its seat (6,) [m, rad]."""
        return self.incidence() @ q

    def observables(self, t, q, v, omega):
        del t, v, omega
        s = self.support
        f = bearing_reactions(s.recovery, s.bearing_matrices, s.operating_loads, self.relative(q))
        return _reaction_dict(s.bearing_numbers, f)


class HousingExcitation(AbstractComponent):
    """External force on the housing, ``F cos(ρ ω t + φ)`` (module docstring).

    **Arguments:**

    - `load`: ``(n,)`` generalised force on the housing's local coordinates per newton of
      applied force (the output row of the excited point and direction: ``outputᵀ e``).
    - `amplitude`: F [N] ≥ 0.
    - `ratio`: ρ, excitation frequency over mesh frequency (> 0; p/q for a periodic response).
    - `phase`: φ [rad] (default 0).
    """

    load: Float[Array, " n"] = eqx.field(converter=_arr)
    amplitude: Float[Array, ""] = eqx.field(converter=_arr)
    ratio: Float[Array, ""] = eqx.field(converter=_arr)
    phase: Float[Array, ""] = eqx.field(converter=_arr, default=0.0)

    def __check_init__(self):
        w = "HousingExcitation"
        if self.load.ndim != 1:
            raise _shape_error(w, "load", self.load.shape, "(n_housing,)")
        check_finite(w, "load", self.load)
        check_nonnegative(w, "amplitude", self.amplitude)
        check_positive(w, "ratio", self.ratio)

    @classmethod
    def at_output(cls, housing: HousingComponent, output: str | int, amplitude, ratio, phase=0.0):
        """The force acting at one of `housing`'s outputs (a name or a row index)."""
        names = housing.output_names
        i = (names.index(output) if output in names else -1) if isinstance(output, str) else int(output)
        if not 0 <= i < housing.output.shape[0]:
            raise ValueError(
                f"`HousingExcitation.at_output(output=...)` got {output!r}; expected a name in "
                f"{housing.output_names} or a row index."
            )
        return cls(housing.output[i], amplitude, ratio, phase)

    @property
    def ndof_local(self) -> int:
        return self.load.shape[0]

    def external_force(self, t, omega):
        return self.load * self.amplitude * jnp.cos(self.ratio * omega * t + self.phase)


class FixedHousingExcitation(AbstractComponent):
    """External force on the housing at a fixed frequency, ``F cos(ω_e t + φ)``.

    As [`hypoidjax.HousingExcitation`][] but with `frequency` ω_e [rad/s] > 0 independent of the
    mesh frequency (a mesh-frequency sweep under one external tone, Fig 6.13). Harmonic balance
    needs ω_e = p ω/q at each point (sub-harmonic order q); time integration needs nothing.
    """

    load: Float[Array, " n"] = eqx.field(converter=_arr)
    amplitude: Float[Array, ""] = eqx.field(converter=_arr)
    frequency: Float[Array, ""] = eqx.field(converter=_arr)
    phase: Float[Array, ""] = eqx.field(converter=_arr, default=0.0)

    def __check_init__(self):
        w = "FixedHousingExcitation"
        if self.load.ndim != 1:
            raise _shape_error(w, "load", self.load.shape, "(n_housing,)")
        check_nonnegative(w, "amplitude", self.amplitude)
        check_positive(w, "frequency", self.frequency)

    @property
    def ndof_local(self) -> int:
        return self.load.shape[0]

    def external_force(self, t, omega):
        del omega
        return self.load * self.amplitude * jnp.cos(self.frequency * t + self.phase)


def _housing_slot(system: Assembly, name: str):
    comp = system.component(name)
    if not isinstance(comp, HousingComponent):
        raise ValueError(f"component {name!r} is a {type(comp).__name__}; expected a HousingComponent.")
    return comp, np.asarray(system.dof_maps[system.component_names.index(name)])


def housing_displacements(system: Assembly, q, name: str = "housing"):
    """Physical housing responses [m] of the internal state(s) `q` (any leading axes)."""
    comp, idx = _housing_slot(system, name)
    return comp.response(system.physical_coordinates(q)[..., idx])


def housing_accelerations(system: Assembly, t, q, v, omega, name: str = "housing"):
    """Accelerations [m/s²] of the housing outputs at one instant of the internal state.

    From the equations of motion ``q'' = M⁻¹ F(t, q, q')`` of the whole assembly, converted to
    SI (``s/τ²``). Use `jax.vmap` over time samples.
    """
    comp, idx = _housing_slot(system, name)
    a = system.vector_field(t, jnp.concatenate([q, v]), omega)[system.ndof :]
    a_si = a * system.scaling.coordinate / system.scaling.time**2
    return comp.response(a_si[idx])


def housing_acceleration_harmonics(system: Assembly, coeffs, fundamental, name: str = "housing"):
    """Acceleration amplitudes [m/s²] of the housing outputs per harmonic, ``(R, n_out)``.

    `coeffs` ``(2R+1, ndof)`` are the full harmonic coefficients (internal units) in the
    layout ``[mean, cos 1, sin 1, ...]`` of fundamental `fundamental` (internal Ω/ν); harmonic
    r has amplitude ``(r w)² |(a_r, b_r)|``.
    """
    comp, idx = _housing_slot(system, name)
    c = jnp.asarray(coeffs)[1:].reshape(-1, 2, coeffs.shape[1])
    x = comp.response((c * system.scaling.coordinate)[..., idx])  # (R, 2, n_out) [m]
    r = jnp.arange(1, c.shape[0] + 1)
    w_si = fundamental / system.scaling.time
    return (r[:, None] * w_si) ** 2 * jnp.sqrt(jnp.sum(x**2, axis=1))


def rms_of_harmonics(amplitudes, axis: int = 0):
    """RMS of a zero-mean periodic signal from its harmonic amplitudes: ``sqrt(Σ a_r²/2)``."""
    return jnp.sqrt(0.5 * jnp.sum(jnp.asarray(amplitudes) ** 2, axis=axis))
