"""Mesh models from data: loaded tooth contact analysis (eqs 5.1-5.5), samples, pitch cones.

**From contact cells (eqs 5.1-5.5).** At each of ``n`` roll angles over one mesh cycle, cell
``i`` has position r_i [m], unit normal n_i and force f_i ≥ 0 [N] in the mesh frame Sm (the
normal points along the force the pinion exerts on the gear). Then ``F = Σ f_i n_i``,
``n = F/|F|`` (5.1-5.2), ``M = Σ f_i r_i × n_i`` (5.4) and the mesh point R solves
``R × F = M`` (5.3). That fixes R only up to a point on the line of action (and exactly only
if ``M·F = 0``; otherwise the wrench has a pitch and we take its central axis,
``R⊥ = F × M / |F|²``). **Choice:** R is the point of that axis nearest the force-weighted
centroid of the contact cells, ``c = Σ f_i r_i / Σ f_i``:
``R = R⊥ + ((c - R⊥)·n) n``. The loaded and unloaded transmission errors e, e0 [m] are
given already projected on the line of action; ``k_m = F/(e - e0)`` (5.5). Every sampled
quantity is fitted by a periodic least-squares Fourier series ([`hypoidjax.fit_samples`][])
and transformed to the pinion and gear frames (`MeshFrames`). The file format is in
``docs/contact_data_format.md``.

**Approximate model from gear design data** ([`spiral_bevel_mesh`][]): pitch-cone theory at
the mean point of a spiral bevel pair (no offset), see its docstring.
"""

import csv
import pathlib

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .._fourier import fit_samples
from .._validation import check_array, check_finite, check_positive
from .mesh import MeshFlank, MeshModel


_arr = lambda a: jnp.asarray(a, float)


class ContactData(eqx.Module):
    """Loaded TCA output of one flank over one mesh cycle (``n`` roll angles, ``m`` cells each).

    - `position` ``(n, m, 3)`` [m], `normal` ``(n, m, 3)`` unit, `force` ``(n, m)`` [N] ≥ 0
      (pad unused cells with zero force), all in the mesh frame Sm;
    - `te_loaded`, `te_unloaded` ``(n,)`` [m], projected on the line of action.

    Samples are taken to be uniform over one mesh cycle (mesh phase ``2π j/n``).
    """

    position: Float[Array, "n m 3"] = eqx.field(converter=_arr)
    normal: Float[Array, "n m 3"] = eqx.field(converter=_arr)
    force: Float[Array, "n m"] = eqx.field(converter=_arr)
    te_loaded: Float[Array, " n"] = eqx.field(converter=_arr)
    te_unloaded: Float[Array, " n"] = eqx.field(converter=_arr)

    def __check_init__(self):
        w = "ContactData"
        n, m = self.force.shape if self.force.ndim == 2 else (None, None)
        if (
            n is None
            or self.position.shape != (n, m, 3)
            or self.normal.shape != (n, m, 3)
            or self.te_loaded.shape != (n,)
            or self.te_unloaded.shape != (n,)
        ):
            raise ValueError(
                f"`{w}(...)` got shapes position {self.position.shape}, normal "
                f"{self.normal.shape}, force {self.force.shape}, te {self.te_loaded.shape}/"
                f"{self.te_unloaded.shape}; expected (n, m, 3), (n, m, 3), (n, m), (n,), (n,)."
            )
        for name in ("position", "normal", "force", "te_loaded", "te_unloaded"):
            check_finite(w, name, getattr(self, name))
        check_array(w, "force", self.force, lambda a: a >= 0, "cell forces >= 0")
        loaded = self.force > 0
        norms = jnp.linalg.norm(self.normal, axis=-1)
        check_array(
            w,
            "normal",
            jnp.where(loaded, norms, 1.0),
            lambda a: abs(a - 1) < 1e-6,
            "unit normals (|n| = 1 within 1e-6) at loaded cells",
        )
        check_positive(w, "force (total per roll angle)", jnp.sum(self.force, axis=1))
        check_positive(w, "te_loaded - te_unloaded", self.te_loaded - self.te_unloaded)


def synthesise(data: ContactData):
    """Eqs 5.1-5.5 at every roll angle: ``dict(force, n, R, km, e0, pitch)`` in the mesh frame.

    `pitch` is ``|M·F|/|F|²`` [m], the wrench pitch (0 when eq 5.3 is exactly solvable).
    """
    f, nn, r = data.force, data.normal, data.position
    F = jnp.einsum("nm,nmj->nj", f, nn)
    Fn = jnp.linalg.norm(F, axis=1)
    n = F / Fn[:, None]
    M = jnp.einsum("nm,nmj->nj", f, jnp.cross(r, nn))
    rperp = jnp.cross(F, M) / (Fn**2)[:, None]
    c = jnp.einsum("nm,nmj->nj", f, r) / jnp.sum(f, axis=1)[:, None]
    R = rperp + jnp.sum((c - rperp) * n, axis=1)[:, None] * n
    km = Fn / (data.te_loaded - data.te_unloaded)
    pitch = jnp.abs(jnp.sum(M * F, axis=1)) / Fn**2
    return dict(force=Fn, n=n, R=R, km=km, e0=data.te_unloaded, pitch=pitch)


class MeshFrames(eqx.Module):
    """Where the mesh frame Sm sits in the pinion and gear frames: ``x_l = rot_l x_m + origin_l``.

    `rot_p`, `rot_g` (3, 3) rotations; `origin_p`, `origin_g` (3,) [m].
    """

    rot_p: Float[Array, "3 3"] = eqx.field(converter=_arr, default_factory=lambda: np.eye(3))
    origin_p: Float[Array, " 3"] = eqx.field(converter=_arr, default_factory=lambda: np.zeros(3))
    rot_g: Float[Array, "3 3"] = eqx.field(converter=_arr, default_factory=lambda: np.eye(3))
    origin_g: Float[Array, " 3"] = eqx.field(converter=_arr, default_factory=lambda: np.zeros(3))

    def __check_init__(self):
        for name in ("rot_p", "rot_g"):
            r = getattr(self, name)
            check_array(
                "MeshFrames",
                name,
                jnp.abs(r @ r.T - jnp.eye(3)).max(),
                lambda a: a < 1e-8,
                "an orthonormal 3x3 rotation",
            )


def flank_from_samples(km, cm, e0, n, R, frames: MeshFrames, n_harmonics: int, coast: bool = False):
    """A [`MeshFlank`][] from per-roll-angle samples in the mesh frame (uniform over one cycle).

    `n` ``(N, 3)`` is the direction of the pinion's force on the gear (for the coast flank,
    of its actual contact force: it is flipped to the drive sense when `coast`).
    """
    n = np.asarray(n, float) * (-1.0 if coast else 1.0)
    R = np.asarray(R, float)
    n_p = n @ np.asarray(frames.rot_p).T
    r_p = R @ np.asarray(frames.rot_p).T + np.asarray(frames.origin_p)
    n_g = -n @ np.asarray(frames.rot_g).T
    r_g = R @ np.asarray(frames.rot_g).T + np.asarray(frames.origin_g)
    fit = lambda v: fit_samples(np.asarray(v, float), n_harmonics).coeffs
    fitv = lambda v: jnp.stack([fit(v[:, j]) for j in range(3)])
    cm = np.broadcast_to(np.asarray(cm, float), np.shape(km))
    return MeshFlank(fit(km), fit(cm), fit(e0), fitv(n_p), fitv(r_p), fitv(n_g), fitv(r_g))


def flank_from_contact(
    data: ContactData, frames: MeshFrames, n_harmonics: int = 3, *, damping=0.0, coast: bool = False
) -> MeshFlank:
    """Eqs 5.1-5.5 then a periodic fit: the mesh flank of a loaded TCA data set.

    `damping` c_m [N s/m] (scalar or per sample; TCA gives none).
    """
    s = synthesise(data)
    return flank_from_samples(s["km"], damping, s["e0"], s["n"], s["R"], frames, n_harmonics, coast)


_CSV_COLUMNS = [
    "flank",
    "sample",
    "roll_angle_rad",
    "cell",
    "rx_m",
    "ry_m",
    "rz_m",
    "nx",
    "ny",
    "nz",
    "force_N",
    "te_loaded_m",
    "te_unloaded_m",
]


def save_contact_data(path, flanks: dict):
    """Write ``{"drive": ContactData, "coast": ContactData}`` as NPZ or CSV (by suffix)."""
    path = pathlib.Path(path)
    if path.suffix == ".npz":
        arrays = {}
        for name, d in flanks.items():
            for field in ("position", "normal", "force", "te_loaded", "te_unloaded"):
                arrays[f"{name}/{field}"] = np.asarray(getattr(d, field))
        np.savez(path, **arrays)
        return
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(_CSV_COLUMNS)
        for name, d in flanks.items():
            n, m = d.force.shape
            for j in range(n):
                for i in range(m):
                    w.writerow(
                        [
                            name,
                            j,
                            2 * np.pi * j / n,
                            i,
                            *np.asarray(d.position[j, i]).tolist(),
                            *np.asarray(d.normal[j, i]).tolist(),
                            float(d.force[j, i]),
                            float(d.te_loaded[j]),
                            float(d.te_unloaded[j]),
                        ]
                    )


def load_contact_data(path) -> dict:
    """Read a contact data file (NPZ or CSV, ``docs/contact_data_format.md``) → ``{flank: ContactData}``."""
    path = pathlib.Path(path)
    out = {}
    if path.suffix == ".npz":
        z = np.load(path)
        for name in sorted({k.split("/")[0] for k in z.files}):
            out[name] = ContactData(
                *(z[f"{name}/{f}"] for f in ("position", "normal", "force", "te_loaded", "te_unloaded"))
            )
        return out
    with path.open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    missing = set(_CSV_COLUMNS) - set(rows[0] if rows else {})
    if missing:
        raise ValueError(f"`load_contact_data(path={str(path)!r})`: missing columns {sorted(missing)}.")
    for name in dict.fromkeys(r["flank"] for r in rows):
        rs = [r for r in rows if r["flank"] == name]
        n = max(int(r["sample"]) for r in rs) + 1
        m = max(int(r["cell"]) for r in rs) + 1
        pos, nor, f = np.zeros((n, m, 3)), np.zeros((n, m, 3)), np.zeros((n, m))
        te, te0 = np.full(n, np.nan), np.full(n, np.nan)
        nor[..., 2] = 1.0
        for r in rs:
            j, i = int(r["sample"]), int(r["cell"])
            pos[j, i] = [float(r[k]) for k in ("rx_m", "ry_m", "rz_m")]
            nor[j, i] = [float(r[k]) for k in ("nx", "ny", "nz")]
            f[j, i] = float(r["force_N"])
            te[j], te0[j] = float(r["te_loaded_m"]), float(r["te_unloaded_m"])
        out[name] = ContactData(pos, nor, f, te, te0)
    return out


def mesh_from_contact_file(
    path, frames: MeshFrames, backlash, n_teeth_pinion: int, n_harmonics: int = 3, damping=0.0
) -> MeshModel:
    """Read a drive + coast contact data file and build the [`MeshModel`][]."""
    d = load_contact_data(path)
    for k in ("drive", "coast"):
        if k not in d:
            raise ValueError(f"`mesh_from_contact_file(path=...)`: flank {k!r} missing; found {sorted(d)}.")
    return MeshModel(
        flank_from_contact(d["drive"], frames, n_harmonics, damping=damping),
        flank_from_contact(d["coast"], frames, n_harmonics, damping=damping, coast=True),
        backlash,
        n_teeth_pinion,
    )


def _unit(v):
    return v / np.linalg.norm(v)


def spiral_bevel_mesh(
    *,
    teeth=(14, 45),
    pitch_angles=(0.3, 1.27),
    spiral_angle=0.48,
    face_width=0.038,
    pinion_mean_radius=0.035,
    pressure_angle=np.deg2rad(20.0),
    specific_stiffness=1.5e9,
    damping=0.0,
    backlash=50e-6,
    hand=1.0,
) -> MeshModel:
    """Approximate mesh model of a spiral bevel pair from design data (Table 5.1), by pitch cones.

    **An approximation for when no contact analysis is at hand**: a single mean point, constant
    stiffness, no transmission error, no offset (a hypoid's offset is not modelled).

    **Construction.** The axes meet at the apex O with shaft angle ``Σ = γ_p + γ_g``. The mean
    point P lies on the pitch-cone element ``a`` at cone distance ``A_m = r_pm / sin γ_p``
    (so the gear's mean radius is ``A_m sin γ_g``). At P: ``t`` is the pinion's pitch-line
    velocity direction (``z_p × P``), ``c`` the outward normal of the pinion pitch cone (towards
    the gear). The force of the pinion on the gear is along
    ``n = cos αn cos β t + h cos αn sin β a + sin αn c`` (drive) and
    ``-cos αn cos β t - h cos αn sin β a + sin αn c`` (coast: tangential and spiral thrust
    reverse, the separating component stays), αn the normal pressure angle, β the mean spiral
    angle, h = ±1 the hand. Pinion frame: origin on its axis at P's axial position, z along
    the pinion axis; gear frame likewise, its z chosen so that positive gear spin closes the
    drive flank. So ``λ_pz = r_pm cos αn cos β`` and ``λ_gz = r_gm cos αn cos β`` (tested).

    **Arguments** (SI): `teeth` (N_p, N_g); `pitch_angles` (γ_p, γ_g) [rad]; `spiral_angle` β;
    `face_width` [m]; `pinion_mean_radius` r_pm [m] (not in Table 5.1: an assumed 35 mm);
    `pressure_angle` αn (not in the table: 20°); `specific_stiffness` [N/m per m of face]
    (default 1.5e9 so that the 38 mm face gives 57 kN/mm, mid-range of Fig 5.7's heavy-load
    55-60 kN/mm; the ISO 6336 single-pair value c' ≈ 14 N/(mm µm) for spur gears would be
    ten times stiffer); `damping` c_m [N s/m]; `backlash` b [m]; `hand` ±1.
    """
    gp, gg = map(float, pitch_angles)
    for name, v in (
        ("face_width", face_width),
        ("pinion_mean_radius", pinion_mean_radius),
        ("specific_stiffness", specific_stiffness),
        ("backlash", backlash),
    ):
        check_positive("spiral_bevel_mesh", name, v)
    for name, v in (
        ("pitch_angles", np.asarray(pitch_angles)),
        ("spiral_angle", spiral_angle),
        ("pressure_angle", pressure_angle),
    ):
        check_array("spiral_bevel_mesh", name, v, lambda a: (a > 0) & (a < np.pi / 2), "angles in (0, π/2) rad")
    sig = gp + gg
    zp = np.array([0.0, 0.0, 1.0])
    zg_axis = np.array([np.sin(sig), 0.0, np.cos(sig)])
    eperp = _unit(zg_axis - np.cos(sig) * zp)
    a = np.cos(gp) * zp + np.sin(gp) * eperp
    Am = pinion_mean_radius / np.sin(gp)
    P = Am * a
    t = _unit(np.cross(zp, P))
    c = -np.sin(gp) * zp + np.cos(gp) * eperp
    ca, sa, cb, sb = np.cos(pressure_angle), np.sin(pressure_angle), np.cos(spiral_angle), np.sin(spiral_angle)
    n_drive = ca * cb * t + hand * ca * sb * a + sa * c
    n_coast = -ca * cb * t - hand * ca * sb * a + sa * c
    # pinion frame: origin on the axis at P's axial position; x towards P
    op = np.dot(P, zp) * zp
    rot_p = np.stack([_unit(P - op), np.cross(zp, _unit(P - op)), zp])  # rows: frame axes in Sm
    # gear frame: z along ± the gear axis so that z_g × (P - o_g) is along -t
    og = np.dot(P, zg_axis) * zg_axis
    zg = zg_axis if np.dot(np.cross(zg_axis, P - og), t) < 0 else -zg_axis
    xg = _unit(P - og)
    rot_g = np.stack([xg, np.cross(zg, xg), zg])
    frames = MeshFrames(rot_p, -rot_p @ op, rot_g, -rot_g @ og)
    km = specific_stiffness * face_width
    one = np.ones(3)
    drive = flank_from_samples(km * one, damping, 0 * one, np.tile(n_drive, (3, 1)), np.tile(P, (3, 1)), frames, 0)
    coast = flank_from_samples(
        km * one, damping, 0 * one, np.tile(n_coast, (3, 1)), np.tile(P, (3, 1)), frames, 0, coast=True
    )
    return MeshModel(drive, coast, backlash, int(teeth[0]))
