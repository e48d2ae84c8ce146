"""Drivelines of chapters 6-7: the Table 6.1/7.2 geared rotor, its housing and its propeller shaft.

Builders that work on any [`hypoidjax.Assembly`][] with named pinion/gear components:

- [`attach_housing`][]: the rotor's shaft-bearing supports become
  [`hypoidjax.HousingMount`][]s onto a [`hypoidjax.HousingComponent`][] (new DOFs appended).
- [`attach_excitation`][]: an external force on a housing output.
- [`attach_propshaft`][]: a Craig-Bampton propeller shaft joined to the pinion by a universal joint.

and the cases of the text ([`table_6_1_rotor`][], [`table_6_2_housing`][],
[`identified_housing`][], [`table_7_1_shaft_parts`][]), registered as presets ``ch6-*`` and
``ch7-*``.

**Assumed values** (the text does not give them; each is a named constant or keyword):

- Rotor: a [`hypoidjax.GearedRotor`][] with Table 6.1's data and the mesh of its gear data
  by [`hypoidjax.spiral_bevel_mesh`][] (14/45 teeth, pitch angles 0.3/1.3 rad, spiral angle
  0.48 rad, face width 0.04 m). Everything the text leaves open is taken from the chapter 5
  heavy-load preset (`ROTOR_DEFAULTS` = `rotor_presets.DEFAULTS` with the "heavy" case):
  mean mesh stiffness 57.5 kN/mm varying ±2.5 kN/mm, first-harmonic TE 20 µm, half backlash
  50 µm, engine torque 400 N m (the contact never opens), mesh damping ratio 0.05,
  structural modal damping ratio 0.02, pinion mean radius 35 mm, pressure angle 20°, and
  the bearing calibration of Fig 5.6 on the Fig 6.7 layout (time-invariant bearings, as
  chapter 7 states). With a housing the rotor's modal damping element stays as computed
  for the grounded rotor and the bearings themselves are undamped.
- Table 6.2 housing: coordinates 1-5 join the pinion's five non-spin coordinates
  ``[x, y, z, θx, θy]`` one to one, 6-10 the gear's, as the text describes; the unit mass
  blocks coupled to rotations are read as 1 kg m² and their stiffnesses as N m/rad.
- Identified housing: the Table 6.2 housing "measured" at 14 points
  ([`hypoidjax.table_6_2_example`][]), modes identified by [`hypoidjax.identify_modes`][]
  (noise-free, 0-2600 Hz), bearing-seat rotations by rigid-body interpolation of points 1-4
  and 5-8. Housing frame: pinion axis y, gear axis x; body frames: `PINION_IN_HOUSING`,
  `GEAR_IN_HOUSING` (body z along the shaft axis).
- Propeller shaft: Table 7.1 tube (Timoshenko, outer-radius reading), far end pinned (the
  gearbox-side universal joint of the transmission), `PROPSHAFT_MODES` = 8 fixed-interface
  modes (four per plane), modal damping ratio `PROPSHAFT_ZETA` = 0.02; joint stiffness
  `JOINT_STIFFNESS` = 1e7 N/m and damping `JOINT_DAMPING` = 200 N s/m in both transverse
  directions, lever L = 0.1 m.

**Internal units**: the rotor's ([`hypoidjax.GearedRotor`][]); housing physical coordinates
in ``ℓ`` (half backlash), modal coordinates in ``ℓ sqrt(m₀)``; the propeller shaft's interface
translations in ``ℓ``, rotations in ``ℓ/(0.1 m)``, modal coordinates in ``ℓ sqrt(m₀)``.
"""

import functools

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._cache import stored
from .._components.housing import (
    MEASURED_POINTS,
    HousingSubstructure,
    bearing_groups,
    modified_mode_shapes,
    table_6_2_example,
    table_6_2_matrices,
)
from .._components.housing_component import (
    FixedHousingExcitation,
    HousingComponent,
    HousingExcitation,
    HousingMount,
    modal_substructure,
)
from .._components.mesh import MeshModel
from .._components.propshaft import UniversalJoint, table_7_1_propshaft
from .._components.propshaft_component import JointComponent, PropshaftComponent
from .._components.shaft import shaft_assembly_example
from .._components.supports import Support, support_from_assembly
from .assembly import Assembly, Scaling
from .geared_rotor import GearedRotor
from .rotor_presets import DEFAULTS, LOAD_CASES, mesh_from_table, rotor_from_table


#: Table 6.1 (= Table 7.2) system and gear data [kg, kg m², N m/rad, m, rad].
TABLE_6_1 = dict(
    engine_inertia=2.0,
    load_inertia=5.0,
    input_stiffness=143400.0,
    output_stiffness=72000.0,
    pinion_mass=24.0,
    gear_mass=120.0,
    pinion_spin_inertia=0.06,
    gear_spin_inertia=2.0,
    pinion_bending_inertia=0.5,
    gear_bending_inertia=2.0,
    teeth=(14, 45),
    spiral_angle=0.48,
    pitch_angles=(0.3, 1.3),
    face_width=0.04,
)
PROPSHAFT_MODES = 8
PROPSHAFT_ZETA = 0.02
JOINT_STIFFNESS = 1e7
JOINT_DAMPING = 200.0
JOINT_LEVER = 0.1
#: Columns: the body axes (x, y, z) in the housing frame (pinion axis y, gear axis x).
PINION_IN_HOUSING = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])
GEAR_IN_HOUSING = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])

#: The assumed values of the chapter 6-7 rotor: the chapter 5 heavy-load assumptions
#: (`rotor_presets.DEFAULTS` with its "heavy" load case), which the text does not vary.
ROTOR_DEFAULTS = {
    **{k: v for k, v in DEFAULTS.items() if k not in ("load", "bearings")},
    **LOAD_CASES["heavy"],
}


def table_6_1_mesh(**overrides) -> MeshModel:
    """The Table 6.1 mesh: pitch-cone geometry of the gear data, the ch5 heavy-load mesh data."""
    return mesh_from_table(TABLE_6_1, _rotor_params(overrides))


def _rotor_params(overrides: dict) -> dict:
    unknown = set(overrides) - set(ROTOR_DEFAULTS)
    if unknown:
        raise ValueError(f"`table_6_1_rotor` got unknown keys {sorted(unknown)}; known: {sorted(ROTOR_DEFAULTS)}")
    return {**ROTOR_DEFAULTS, **overrides}


@functools.lru_cache(maxsize=4)
def _supports(radial_to_axial: float, length_factor: float, elements_per_span: int):
    """The Fig 6.7 pinion and gear supports (time-invariant; computed once per set of keys)."""
    out = []
    for body, numbers in (("pinion", (1, 2)), ("gear", (3, 4))):
        asm = shaft_assembly_example(
            body,
            "6.1",
            radial_to_axial=radial_to_axial,
            length_factor=length_factor,
            elements_per_span=elements_per_span,
        )
        out.append(support_from_assembly(asm, numbers))
    return tuple(out)


@stored
def table_6_1_rotor(**overrides) -> GearedRotor:
    """The 14-DOF [`hypoidjax.GearedRotor`][] of Table 6.1 / 7.2 (module docstring).

    Keyword overrides: the keys of `ROTOR_DEFAULTS` (mesh stiffness and its variation, TE
    amplitude, backlash, mesh geometry assumptions, damping ratios, engine torque, bearing
    calibration, FE mesh of the shafts).
    """
    p = _rotor_params(overrides)
    ps, gs = _supports(float(p["radial_to_axial"]), float(p["length_factor"]), int(p["elements_per_span"]))
    mesh_keys = (
        "mesh_stiffness",
        "stiffness_variation",
        "te_amplitude",
        "backlash",
        "pinion_mean_radius",
        "pressure_angle",
        "mesh_damping_ratio",
    )
    return rotor_from_table(TABLE_6_1, table_6_1_mesh(**{k: p[k] for k in mesh_keys}), (ps, gs), p)


def _rebuild(asm: Assembly, components, dof_maps, names, new_dofs, new_scales) -> Assembly:
    sc = asm.scaling
    scaling = Scaling(jnp.concatenate([sc.coordinate, jnp.asarray(new_scales, float)]), sc.length, sc.time, sc.mass)
    return Assembly(tuple(components), tuple(dof_maps), asm.dof_names + tuple(new_dofs), tuple(names), scaling)


def attach_housing(
    asm: Assembly, housing: HousingComponent, seats: dict, name: str = "housing", coordinate_scale=None
) -> Assembly:
    """`asm` with `housing` on new DOFs and the supports in `seats` mounted on it.

    **Arguments:**

    - `asm`: an [`hypoidjax.Assembly`][] whose components named in `seats` are
      [`hypoidjax.Support`][]s on a body's six coordinates.
    - `housing`: a [`hypoidjax.HousingComponent`][] (n_h local coordinates).
    - `seats`: ``{support name: P (6, n_h)}``, each support's bearing seat per housing
      coordinate (module docstring of `housing_component`).
    - `name`: the housing component's name; its DOFs are ``name_1 .. name_n``.
    - `coordinate_scale`: internal unit of the housing DOFs (default ``ℓ`` for physical,
      ``ℓ sqrt(m₀)`` for modal coordinates).

    Returns a plain [`hypoidjax.Assembly`][] (the supports keep their names).
    """
    n0, nh = asm.ndof, housing.ndof_local
    hdofs = tuple(range(n0, n0 + nh))
    comps, maps = list(asm.components), list(asm.dof_maps)
    for sname, seat in seats.items():
        i = asm.component_names.index(sname) if sname in asm.component_names else -1
        if i < 0 or not isinstance(comps[i], Support):
            raise ValueError(
                f"`attach_housing(seats=...)` names {sname!r}; expected a Support of {asm.component_names}."
            )
        mount = HousingMount(comps[i], seat)
        if mount.n_housing != nh:
            raise ValueError(
                f"`attach_housing(seats=...)` seat of {sname!r} has {mount.n_housing} columns; expected {nh}."
            )
        comps[i], maps[i] = mount, tuple(maps[i]) + hdofs
    sc = asm.scaling
    if coordinate_scale is None:
        coordinate_scale = sc.length * (jnp.sqrt(sc.mass) if housing.is_modal else 1.0)
    comps.append(housing)
    maps.append(hdofs)
    return _rebuild(
        asm,
        comps,
        maps,
        asm.component_names + (name,),
        tuple(f"{name}_{k + 1}" for k in range(nh)),
        jnp.full(nh, coordinate_scale),
    )


def attach_excitation(
    asm: Assembly,
    output,
    amplitude,
    ratio=None,
    housing: str = "housing",
    name: str = "excitation",
    phase=0.0,
    frequency_hz=None,
) -> Assembly:
    """`asm` with an external force at `output` (name or row) of the housing `housing`.

    Either `ratio` (a [`hypoidjax.HousingExcitation`][] at `ratio` × mesh frequency) or
    `frequency_hz` (a [`hypoidjax.FixedHousingExcitation`][] at a fixed frequency [Hz]).
    """
    comp = asm.component(housing)
    if (ratio is None) == (frequency_hz is None):
        raise ValueError("`attach_excitation` needs exactly one of `ratio` and `frequency_hz`.")
    exc = HousingExcitation.at_output(comp, output, amplitude, 1.0 if ratio is None else ratio, phase)
    if frequency_hz is not None:
        exc = FixedHousingExcitation(exc.load, exc.amplitude, 2 * np.pi * jnp.asarray(frequency_hz, float), exc.phase)
    i = asm.component_names.index(housing)
    return Assembly(
        asm.components + (exc,),
        asm.dof_maps + (asm.dof_maps[i],),
        asm.dof_names,
        asm.component_names + (name,),
        asm.scaling,
    )


def attach_propshaft(
    asm: Assembly, shaft: PropshaftComponent, joint: UniversalJoint, pinion: str = "pinion"
) -> Assembly:
    """`asm` with the propeller shaft on new DOFs ``shaft_1 ..`` joined to the body `pinion`."""
    n0, ns = asm.ndof, shaft.ndof_local
    sdofs = tuple(range(n0, n0 + ns))
    pmap = asm.dof_maps[asm.component_names.index(pinion)]
    sc = asm.scaling
    scales = [sc.length, sc.length, sc.length / 0.1, sc.length / 0.1] + [sc.length * jnp.sqrt(sc.mass)] * (ns - 4)
    return _rebuild(
        asm,
        asm.components + (shaft, JointComponent(joint)),
        asm.dof_maps + (sdofs, sdofs[:2] + tuple(pmap)),
        asm.component_names + ("propshaft", "universal_joint"),
        tuple(f"shaft_{k + 1}" for k in range(ns)),
        jnp.stack([jnp.asarray(x, float) for x in scales]),
    )


def _selection(cols) -> np.ndarray:
    """Seat map of the Table 6.2 coupling: body non-spin DOF j ↔ housing coordinate cols[j]."""
    p = np.zeros((6, 10))
    for j, c in enumerate(cols):
        p[j, c] = 1.0
    return p


def table_6_2_housing(n_modes: int | None = None) -> tuple[HousingComponent, dict]:
    """The Table 6.2 housing and its seats: physical (``n_modes=None``, eq 6.24) or its first `n_modes` modes.

    Outputs: the ten mass blocks ``block1 .. block10``. Coordinates 1-5 join the pinion's
    ``[x, y, z, θx, θy]``, 6-10 the gear's (module docstring).
    """
    M, C, K = table_6_2_matrices()
    seat = {"pinion_support": _selection(range(5)), "gear_support": _selection(range(5, 10))}
    names = tuple(f"block{i + 1}" for i in range(10))
    if n_modes is None:
        return HousingComponent.physical(M, C, K, output_names=names), seat
    sub = modal_substructure(M, C, K)
    sub = sub.truncate(n_modes) if n_modes < sub.n_modes else sub
    return HousingComponent.modal(sub, output_names=names), {k: v @ sub.shapes for k, v in seat.items()}


@functools.lru_cache(maxsize=2)
def _identified_model(step_hz: float):
    from .._components.modal_id import identify_modes, receptance

    M, C, K, T, inputs = table_6_2_example()
    f = np.arange(step_hz, 2600.0 + step_hz / 2, step_hz)
    H = receptance(M, C, K, f, T, inputs)
    return identify_modes(f, H, 10, inputs, max_order=20, residues="efrf").model


def _body_rows(rot):
    r = np.asarray(rot)
    return np.block([[r.T, np.zeros((3, 3))], [np.zeros((3, 3)), r.T]])


def identified_housing(n_modes: int = 10, step_hz: float = 10.0) -> tuple[HousingComponent, dict]:
    """The housing identified from the synthetic 14-point measurement, first `n_modes` modes.

    Outputs ``p1_x, p1_y, p1_z, ..., p14_z``: translations of the measured points [m]. Seats:
    rigid-body interpolation of points 1-4 (pinion bearing) and 5-8 (gear bearing), rotated
    into the body frames (`PINION_IN_HOUSING`, `GEAR_IN_HOUSING`).
    """
    model = _identified_model(float(step_hz)).truncate(n_modes)
    phim = np.asarray(modified_mode_shapes(model.shapes, bearing_groups(), keep_dofs=[]))
    seats = {
        "pinion_support": _body_rows(PINION_IN_HOUSING) @ phim[0:6],
        "gear_support": _body_rows(GEAR_IN_HOUSING) @ phim[6:12],
    }
    sub = HousingSubstructure(model.omega, model.zeta, model.shapes)
    names = tuple(f"p{k + 1}_{d}" for k in range(len(MEASURED_POINTS)) for d in "xyz")
    return HousingComponent.modal(sub, output_names=names), seats


#: Excited (point, direction) pairs of the text's two cases, "point 1" and "point 2": the
#: measured points 1 and 2 (pinion bearing boss), housing y.
EXTERNAL_POINTS = {"point1": "p1_y", "point2": "p2_y"}
EXTERNAL_AMPLITUDE = 2000.0


def table_7_1_shaft_parts(
    n_modes: int = PROPSHAFT_MODES,
    zeta=PROPSHAFT_ZETA,
    stiffness=JOINT_STIFFNESS,
    damping=JOINT_DAMPING,
    lever=JOINT_LEVER,
    elements_per_section: int = 8,
) -> tuple[PropshaftComponent, UniversalJoint]:
    """The Table 7.1 shaft (far end pinned) as a Craig-Bampton component and its universal joint."""
    cb = _craig_bampton(int(n_modes), float(zeta), int(elements_per_section))
    return PropshaftComponent(cb), UniversalJoint(stiffness, stiffness, damping, damping, lever)


@functools.lru_cache(maxsize=8)
def _craig_bampton(n_modes: int, zeta: float, elements_per_section: int):
    shaft = table_7_1_propshaft(elements_per_section=elements_per_section)
    return shaft.craig_bampton(n_modes, zeta=zeta, far_end="pinned")


@stored
def ch6_rotor_with_housing(kind: str = "full", n_modes: int = 10, **rotor) -> Assembly:
    """Table 6.1 rotor with the Table 6.2 housing (``"full"``, ``"partial"``) or the identified one."""
    asm = table_6_1_rotor(**rotor)
    if kind == "full":
        housing, seats = table_6_2_housing()
    elif kind == "partial":
        housing, seats = table_6_2_housing(n_modes)
    elif kind == "identified":
        housing, seats = identified_housing(n_modes)
    else:
        raise ValueError(
            f"`ch6_rotor_with_housing(kind=...)` got {kind!r}; expected 'full', 'partial' or 'identified'."
        )
    return attach_housing(asm, housing, seats)


@stored
def ch6_external(point: str = "point1", ratio=6 / 5, n_modes: int = 10, frequency_hz=None, **rotor) -> Assembly:
    """Identified housing (`n_modes`) with 2000 N at `point` ("point1"/"point2").

    At `ratio` × the mesh frequency, or at a fixed `frequency_hz` (then `ratio` is ignored).
    """
    if point not in EXTERNAL_POINTS:
        raise ValueError(f"`ch6_external(point=...)` got {point!r}; expected one of {list(EXTERNAL_POINTS)}.")
    asm = ch6_rotor_with_housing("identified", n_modes, **rotor)
    if frequency_hz is not None:
        return attach_excitation(asm, EXTERNAL_POINTS[point], EXTERNAL_AMPLITUDE, frequency_hz=frequency_hz)
    return attach_excitation(asm, EXTERNAL_POINTS[point], EXTERNAL_AMPLITUDE, ratio)


@stored
def ch7_rotor_with_propshaft(lever=JOINT_LEVER, **parts) -> Assembly:
    """Table 7.2 rotor (= Table 6.1) with the Table 7.1 propeller shaft and universal joint."""
    shaft, joint = table_7_1_shaft_parts(lever=lever, **parts)
    return attach_propshaft(table_6_1_rotor(), shaft, joint)


DRIVELINE_PRESETS = {
    "ch6-rotor": ("Table 6.1 geared rotor (14 DOF), rigid housing", table_6_1_rotor),
    "ch6-housing-full": (
        "Table 6.1 rotor + Table 6.2 housing, full coupling (eq 6.24)",
        lambda: ch6_rotor_with_housing("full"),
    ),
    "ch6-housing-partial-5": (
        "Table 6.1 rotor + Table 6.2 housing, first 5 modes (eqs 6.25-6.26)",
        lambda: ch6_rotor_with_housing("partial", 5),
    ),
    "ch6-housing-identified-10": (
        "Table 6.1 rotor + identified housing, 10 modes",
        lambda: ch6_rotor_with_housing("identified", 10),
    ),
    "ch6-housing-identified-5": (
        "Table 6.1 rotor + identified housing, 5 modes",
        lambda: ch6_rotor_with_housing("identified", 5),
    ),
    "ch6-external-point1": (
        "identified housing (10 modes), 2000 N at point 1 at 6/5 of the mesh frequency",
        lambda: ch6_external("point1"),
    ),
    "ch6-external-point2": (
        "identified housing (10 modes), 2000 N at point 2 at 6/5 of the mesh frequency",
        lambda: ch6_external("point2"),
    ),
    "ch7-rotor": ("Table 7.2 geared rotor (= Table 6.1), rigid propeller shaft", table_6_1_rotor),
    "ch7-propshaft-L0.1": (
        "Table 7.2 rotor + Table 7.1 propeller shaft (CB, 8 modes), joint lever L = 0.1 m",
        lambda: ch7_rotor_with_propshaft(0.1),
    ),
    "ch7-propshaft-L0.15": (
        "Table 7.2 rotor + Table 7.1 propeller shaft (CB, 8 modes), joint lever L = 0.15 m",
        lambda: ch7_rotor_with_propshaft(0.15),
    ),
}


@eqx.filter_jit
def _hbm_batch(system, omega, hb):
    from .._solvers.hbm import solve_hbm

    def one(w):
        # plain Newton: under vmap a Levenberg-Marquardt fallback would run at every point
        sol = solve_hbm(system, w, hb, damped_fallback=False)
        return sol.coeffs, sol.converged

    return jax.vmap(one)(omega)


@eqx.filter_jit
def _observable_batch(system, coeffs, omega, hb):
    def one(c, w):
        t, q, v, _ = hb.states(c, w)
        return jax.vmap(lambda ti, qi, vi: system.observables(ti, qi, vi, w))(t, q, v)

    return jax.vmap(one)(coeffs, omega)


def hbm_points(system: Assembly, hz, n_harmonics: int, subharmonic: int = 1):
    """Harmonic balance (condensed) at each mesh frequency of `hz` [Hz], one compiled batch.

    Each point starts from the linear solution (`hb.initial_coeffs`): suited to drivelines whose
    contact stays closed (no folds to follow). Returns ``(omega, coeffs, converged)``:
    internal Ω ``(P,)``, full coefficients ``(P, 2R+1, ndof)`` and the convergence mask.
    Systems of the same structure share one compilation.
    """
    from .._solvers.condensed import CondensedHarmonicBalance

    omega = system.hz_to_omega(jnp.asarray(hz, float))
    coeffs, ok = _hbm_batch(system, omega, CondensedHarmonicBalance(n_harmonics, subharmonic=subharmonic))
    return omega, coeffs, ok


def observable_samples(system: Assembly, coeffs, omega, n_harmonics: int, subharmonic: int = 1, n_samples=None):
    """Every observable (SI) at `n_samples` instants of the response period: ``{name: (P, n)}``."""
    from .._solvers.hbm import HarmonicBalance

    return _observable_batch(system, coeffs, omega, HarmonicBalance(n_harmonics, n_samples, subharmonic))


def mesh_force_samples(system: Assembly, coeffs, omega, n_harmonics: int, subharmonic: int = 1, n_samples=None):
    """Mesh force F_m [N] at `n_samples` instants of the response period, ``(P, n)`` for ``(P, 2R+1, ndof)``."""
    return observable_samples(system, coeffs, omega, n_harmonics, subharmonic, n_samples)["mesh_force"]
