"""Chapter 5 geared-rotor presets (Table 5.1, Figs 5.5-5.14) and their TOML form.

Table 5.1 gives the inertias, shaft stiffnesses, masses, the gear blank data and the
bearings; everything else is a named parameter of [`table_5_1_rotor`][] with its assumption:

- **Mesh** ([`hypoidjax.spiral_bevel_mesh`][], pitch-cone approximation, no offset): pinion
  mean radius `pinion_mean_radius` = 35 mm and normal pressure angle 20° (not in the table);
  the gear face width 0.038 m; line of action and mesh point constant per flank.
- **Mesh stiffness**: mean `mesh_stiffness` = 57.5 kN/mm, the middle of Fig 5.7's heavy-load
  55-60 kN/mm; the heavy-load mesh varies over a mesh cycle with first-harmonic amplitude
  `stiffness_variation` = 2.5 kN/mm (so 55-60 kN/mm as in Fig 5.7), the light-load mesh is
  time-invariant.
- **Unloaded transmission error**: ``e0 = te_amplitude · sin φ`` with 20 µm (heavy) and
  6 µm (light): assumed (the text gives no TE for chapter 5). Away from resonance the dynamic
  mesh force is about ``k_m e0`` (60 N/µm), so the light case keeps contact there and loses it
  near the 115 Hz and 360 Hz resonances (linear estimate 300 and 170 N/µm).
- **Half backlash** b = 50 µm (assumed; the heavy-load case keeps contact except briefly at
  the peak of its main resonance near 114 Hz, where the least mesh force is about -280 N).
- **Engine torque**: 400 N m (heavy: static mesh force ≈ 13.7 kN, static deflection ≈ 240 µm;
  the largest linear dynamic mesh force, ≈ 6 kN near 115 Hz, stays below it) and 25 N m
  (light: ≈ 0.86 kN, 15 µm). Assumed.
- **Damping**: mesh damping ratio 0.05 on the effective torsional mass, structural modal
  damping ratio 0.02 (assumed).
- **Bearings**: Table 5.1's rollers on the Fig 5.5 layout (shaft diameters 50/60 mm,
  [`hypoidjax.shaft_assembly_example`][]); each at its axial preload with a radial load of
  `radial_to_axial` × preload and roller effective length × `length_factor`, the values
  [`hypoidjax._components.bearing.calibrate_to_band`][] finds for bearing #1 to span Fig 5.6's
  2510-2550 kN/mm k_xx band (with axial preload only the stiffness would not vary with the
  orbit; the same ratio and factor are used for all four bearings: assumed).
"""

import functools

import jax.numpy as jnp
import numpy as np

from .._cache import stored
from .._components.bodies import RigidBody
from .._components.mesh import MeshFlank, MeshModel
from .._components.mesh_synthesis import spiral_bevel_mesh
from .._components.shaft import shaft_assembly_example
from .._components.supports import support_from_assembly
from .geared_rotor import GearedRotor, mesh_damping


TABLE_5_1 = dict(
    engine_inertia=1.3,
    load_inertia=2.7,
    input_stiffness=143400.0,
    output_stiffness=62000.0,
    pinion_mass=22.0,
    gear_mass=68.4,
    pinion_spin_inertia=0.038,
    gear_spin_inertia=0.78,
    pinion_bending_inertia=0.34,
    gear_bending_inertia=0.61,
    teeth=(14, 45),
    spiral_angle=0.48,
    pitch_angles=(0.3, 1.27),
    face_width=0.038,
)
"""Table 5.1 (SI; the text's 'kg' for the engine/load inertias read as kg m²)."""

BEARING_CALIBRATION = dict(radial_to_axial=2.1776091907768, length_factor=0.6240374213103532)
"""`calibrate_to_band(1)` for Fig 5.6's band (tested to reproduce it)."""

LOAD_CASES = {
    "heavy": dict(engine_torque=400.0, stiffness_variation=2.5e6, te_amplitude=20e-6),
    "light": dict(engine_torque=25.0, stiffness_variation=0.0, te_amplitude=6e-6),
}

DEFAULTS = dict(
    load="heavy",
    bearings="ti",
    mesh_stiffness=57.5e6,
    backlash=50e-6,
    pinion_mean_radius=0.035,
    pressure_angle=float(np.deg2rad(20.0)),
    mesh_damping_ratio=0.05,
    structural_damping_ratio=0.02,
    engine_torque=None,
    stiffness_variation=None,
    te_amplitude=None,
    radial_to_axial=BEARING_CALIBRATION["radial_to_axial"],
    length_factor=BEARING_CALIBRATION["length_factor"],
    elements_per_span=4,
)
"""Every assumed value (module docstring); `None` = the load case's value."""


def _flank(flank: MeshFlank, stiffness, damping, te) -> MeshFlank:
    return MeshFlank(stiffness, damping, te, flank.n_p, flank.r_p, flank.n_g, flank.r_g)


def mesh_from_table(t: dict, p: dict) -> MeshModel:
    """The mesh of a gear-data table `t` (teeth, pitch and spiral angles, face width, spin
    inertias) with the resolved assumed values `p` (mesh stiffness and its first-harmonic
    variation, TE amplitude, backlash, mean radius, pressure angle, mesh damping ratio ζ_m)."""
    base = spiral_bevel_mesh(
        teeth=t["teeth"],
        pitch_angles=t["pitch_angles"],
        spiral_angle=t["spiral_angle"],
        face_width=t["face_width"],
        pinion_mean_radius=p["pinion_mean_radius"],
        pressure_angle=p["pressure_angle"],
        specific_stiffness=p["mesh_stiffness"] / t["face_width"],
        backlash=p["backlash"],
    )
    c = mesh_damping(base, t["pinion_spin_inertia"], t["gear_spin_inertia"], p["mesh_damping_ratio"])
    te = jnp.array([0.0, 0.0, p["te_amplitude"]])
    if isinstance(p["stiffness_variation"], (int, float)) and p["stiffness_variation"] == 0:
        # A time-invariant mesh stores constant series: its Jacobian is then piecewise
        # constant (static shapes), which Floquet propagates exactly, interval by interval.
        k, c = jnp.array([p["mesh_stiffness"]]), jnp.stack([c])
    else:
        k = jnp.array([p["mesh_stiffness"], p["stiffness_variation"], 0.0])
        c = jnp.stack([c, 0.0 * c, 0.0 * c])
    return MeshModel(_flank(base.drive, k, c, te), _flank(base.coast, k, c, te), base.backlash, base.n_teeth_pinion)


def table_5_1_mesh(**overrides) -> MeshModel:
    """The Table 5.1 mesh of a preset (the mesh keys of `DEFAULTS`, damping from ζ_m)."""
    return mesh_from_table(TABLE_5_1, _params(overrides))


def rotor_from_table(t: dict, mesh: MeshModel, supports, p: dict) -> GearedRotor:
    """The 14-DOF rotor of a system-data table `t` (inertias, masses, shaft stiffnesses) with its
    mesh, its (pinion, gear) supports and the resolved engine torque and structural damping."""
    ps, gs = supports
    return GearedRotor.build(
        mesh=mesh,
        pinion=RigidBody(t["pinion_mass"], t["pinion_bending_inertia"], t["pinion_spin_inertia"]),
        gear=RigidBody(t["gear_mass"], t["gear_bending_inertia"], t["gear_spin_inertia"]),
        pinion_support=ps,
        gear_support=gs,
        engine_inertia=t["engine_inertia"],
        load_inertia=t["load_inertia"],
        input_stiffness=t["input_stiffness"],
        output_stiffness=t["output_stiffness"],
        engine_torque=p["engine_torque"],
        structural_damping_ratio=p["structural_damping_ratio"],
    )


def _params(overrides: dict) -> dict:
    unknown = set(overrides) - set(DEFAULTS)
    if unknown:
        raise ValueError(f"`table_5_1_rotor` got unknown keys {sorted(unknown)}; known: {sorted(DEFAULTS)}")
    p = {**DEFAULTS, **overrides}
    if p["load"] not in LOAD_CASES:
        raise ValueError(f"`table_5_1_rotor(load=...)` got {p['load']!r}; expected one of {sorted(LOAD_CASES)}.")
    if p["bearings"] not in ("ti", "tv"):
        raise ValueError(f"`table_5_1_rotor(bearings=...)` got {p['bearings']!r}; expected 'ti' or 'tv'.")
    for key, val in LOAD_CASES[p["load"]].items():
        if p[key] is None:
            p[key] = val
    return p


def table_5_1_supports(bearings: str = "ti", **overrides):
    """Pinion and gear supports of Fig 5.5 (bearings 1-2 and 3-4), time-invariant or varying.

    Built once per distinct set of values in a process (the bearing operating points and
    condensations take seconds to compile); the returned modules are immutable.
    """
    p = _params({**overrides, "bearings": bearings})
    return _supports(
        p["bearings"] == "tv", float(p["radial_to_axial"]), float(p["length_factor"]), int(p["elements_per_span"])
    )


@functools.lru_cache(maxsize=16)
def _supports(tv: bool, radial_to_axial: float, length_factor: float, elements_per_span: int):
    out = []
    for body, numbers, teeth in (("pinion", (1, 2), TABLE_5_1["teeth"][0]), ("gear", (3, 4), TABLE_5_1["teeth"][1])):
        asm = _shaft(body, radial_to_axial, length_factor, elements_per_span)
        out.append(support_from_assembly(asm, numbers, time_varying=tv, n_teeth=teeth))
    return tuple(out)


@functools.lru_cache(maxsize=16)
def _shaft(body: str, radial_to_axial: float, length_factor: float, elements_per_span: int):
    return shaft_assembly_example(
        body, "5.1", radial_to_axial=radial_to_axial, length_factor=length_factor, elements_per_span=elements_per_span
    )


@stored
def table_5_1_rotor(**overrides) -> GearedRotor:
    """The chapter 5 rotor of Table 5.1 with the assumed values of `DEFAULTS` overridden.

    `load` = ``"heavy"`` (time-varying mesh stiffness 55-60 kN/mm, in contact except at the
    peak of the main resonance) or ``"light"`` (time-invariant mesh, contact loss and
    backlash); `bearings` = ``"ti"`` (roller-pass averaged) or ``"tv"`` (roller orbit, eq 5.9).
    """
    p = _params(overrides)
    mesh_keys = ("mesh_stiffness", "backlash", "pinion_mean_radius", "pressure_angle", "mesh_damping_ratio")
    mesh = table_5_1_mesh(
        **{k: p[k] for k in mesh_keys},
        load=p["load"],
        stiffness_variation=p["stiffness_variation"],
        te_amplitude=p["te_amplitude"],
    )
    supports = table_5_1_supports(
        p["bearings"],
        radial_to_axial=p["radial_to_axial"],
        length_factor=p["length_factor"],
        elements_per_span=p["elements_per_span"],
    )
    return rotor_from_table(TABLE_5_1, mesh, supports, p)


_LOAD_TEXT = {"heavy": "TV mesh 55-60 kN/mm, contact kept off the main resonance peak", "light": "TI mesh, backlash"}
_BEARING_TEXT = {"ti": "roller-pass averaged", "tv": "time-varying (roller orbit)"}

ROTOR_PRESETS = {
    f"ch5-{load}-{b}": (
        f"Table 5.1 rotor, {load} load ({_LOAD_TEXT[load]}), {_BEARING_TEXT[b]} bearings",
        lambda load=load, b=b: table_5_1_rotor(load=load, bearings=b),
    )
    for load in ("heavy", "light")
    for b in ("ti", "tv")
}


_POSITIVE = ("mesh_stiffness", "backlash", "pinion_mean_radius", "pressure_angle", "engine_torque", "length_factor")
_NONNEGATIVE = ("mesh_damping_ratio", "structural_damping_ratio", "stiffness_variation", "radial_to_axial")


def rotor_from_config(d: dict) -> GearedRotor:
    """A rotor from a TOML ``[model]`` table: ``kind = "geared-rotor"``, ``preset = "ch5-..."``, overrides.

    Overrides are the keys of `DEFAULTS` (except `load` and `bearings`, which the preset
    fixes unless given). Raises ``ValueError`` naming the key path ``model.<key>``.
    """
    d = dict(d)
    kind = d.pop("kind", "geared-rotor")
    if kind != "geared-rotor":
        raise ValueError(f"`model.kind` got {kind!r}; expected 'geared-rotor'.")
    name = d.pop("preset", "ch5-heavy-ti")
    if name not in ROTOR_PRESETS:
        raise ValueError(f"`model.preset` got {name!r}; expected one of {sorted(ROTOR_PRESETS)}.")
    _, load, b = name.split("-")
    for key, val in d.items():
        if key not in DEFAULTS:
            raise ValueError(f"`model.{key}` is not a geared-rotor parameter; expected one of {sorted(DEFAULTS)}.")
        if key in ("load", "bearings"):
            if not isinstance(val, str):
                raise ValueError(f"`model.{key}` got {val!r}; expected a string.")
        elif key == "elements_per_span":
            if isinstance(val, bool) or not isinstance(val, int) or val < 1:
                raise ValueError(f"`model.{key}` got {val!r}; expected an integer >= 1.")
        elif isinstance(val, bool) or not isinstance(val, (int, float)) or not np.isfinite(val):
            raise ValueError(f"`model.{key}` got {val!r}; expected a finite number.")
        elif key in _POSITIVE and val <= 0:
            raise ValueError(f"`model.{key}` got {val!r}; expected a number > 0.")
        elif key in _NONNEGATIVE and val < 0:
            raise ValueError(f"`model.{key}` got {val!r}; expected a number >= 0.")
    p = {"load": load, "bearings": b, **d}
    try:
        return table_5_1_rotor(**p)
    except ValueError as err:
        raise ValueError(f"`model` ({name}): {err}") from None
