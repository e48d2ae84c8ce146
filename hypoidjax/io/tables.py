"""Tables of continued branches (``branch.csv``): columns from the system's observables when it has them.

- A system with physical observables (``system.observables(t, q, v, Ω) -> {name: value}``,
  e.g. the geared rotor's mesh force and bearing reactions) gets, per point, the mesh
  frequency in Hz and the mean, RMS (of signal − mean: the *dynamic* value), max and min of
  every observable, each column named with its unit (``mesh_force_rms_N``); the RMS of the
  mesh force is also written as ``dynamic_mesh_force_N``.
- Otherwise (the dimensionless torsional pair) the output coordinate's mean, RMS, max and
  min, in Hz and µm as well when the model has [`hypoidjax.DimensionalScales`][].

Both also carry the stability, the largest Floquet multiplier modulus, the bifurcation label,
the Newton iterations and the output coordinate's harmonic coefficients.
"""

import jax
import jax.numpy as jnp
import numpy as np


COMMON_COLUMNS = ["omega", "stable", "max_abs_multiplier", "bifurcation", "newton_iterations", "converged"]
COORDINATE_COLUMNS = ["omega", "mean", "rms", "stable", "xmax", "xmin", *COMMON_COLUMNS[2:]]
SCALED_COLUMNS = ["frequency_hz", "mean_um", "rms_um"]
STATISTICS = ("mean", "rms", "max", "min")


def observable_unit(system, name: str) -> str:
    """The SI unit of observable `name`: from ``system.observable_units()`` when the system has it,
    otherwise from the name (``*moment*``: N m; ``dte``, ``*deflection*``, ``*displacement*``: m;
    else N)."""
    units = getattr(system, "observable_units", None)
    if units is not None:
        u = units().get(name)
        if u is not None:
            return u
    if "moment" in name:
        return "N m"
    if name == "dte" or "deflection" in name or "displacement" in name:
        return "m"
    return "N"


def has_observables(system) -> bool:
    """Whether `system` reports physical observables (a non-empty ``observables`` dict)."""
    fn = getattr(system, "observables", None)
    if fn is None:
        return False
    q = jax.ShapeDtypeStruct((system.ndof,), jnp.float64)
    return bool(jax.eval_shape(lambda q, v: fn(0.0, q, v, 1.0), q, q))  # traced, not evaluated


def frequency_to_hz(system):
    """A function Ω → mesh frequency [Hz] for `system`, or ``None`` when it has no physical scale."""
    if hasattr(system, "omega_to_hz"):
        return lambda w: np.asarray(system.omega_to_hz(w), float)
    scales = getattr(system, "scales", None)
    if scales is not None:
        return lambda w: np.asarray(scales.omega_to_hz(w), float)
    return None


def hz_to_frequency(system):
    """The inverse of `frequency_to_hz` (or ``None``)."""
    if hasattr(system, "hz_to_omega"):
        return lambda f: float(system.hz_to_omega(f))
    scales = getattr(system, "scales", None)
    if scales is not None:
        return lambda f: float(scales.hz_to_omega(f))
    return None


def column_name(name: str, stat: str, unit: str) -> str:
    return f"{name}_{stat}_{unit.replace(' ', '')}"


def _common(d, i, mu) -> dict:
    return dict(
        omega=float(d["omega"][i]),
        stable=bool(d["stable"][i]),
        max_abs_multiplier=float(mu[i, 0]) if mu.shape[1] else float("nan"),
        bifurcation=d["label"][i],
        newton_iterations=int(d["iterations"][i]),
        converged=bool(d["converged"][i]),
    )


def branch_table(branch, system, stats: dict | None = None) -> tuple[list[dict], list[str], dict]:
    """``(rows, columns, units)`` of `branch` (a [`hypoidjax.Branch`][]) of `system`.

    `stats`: ``{observable: {statistic: (n_points,) array}}`` as returned by
    `hypoidjax._solvers.observables.branch_statistics`; given (or a system with observables),
    the observable columns are written, otherwise the output coordinate's. `units` maps each
    physical column to its unit.
    """
    d = branch.to_numpy()
    mu = np.abs(d["multipliers"])
    n = len(d["omega"])
    dof = branch.dof
    coeff_cols = [f"x{j}" for j in range(d["coeffs"].shape[1])]
    to_hz = frequency_to_hz(system)
    rows: list[dict] = []
    units: dict[str, str] = {}
    if stats is not None:
        names = sorted(stats)
        obs_cols = []
        if "mesh_force" in stats:
            obs_cols.append("dynamic_mesh_force_N")
            units["dynamic_mesh_force_N"] = "N (RMS of the mesh force minus its mean)"
        for name in names:
            unit = observable_unit(system, name)
            for stat in STATISTICS:
                col = column_name(name, stat, unit)
                obs_cols.append(col)
                units[col] = unit
        columns = ["omega", "mesh_frequency_hz", *COMMON_COLUMNS[1:], *obs_cols, *coeff_cols]
        units["mesh_frequency_hz"] = "Hz"
        for i in range(n):
            row = _common(d, i, mu)
            row["mesh_frequency_hz"] = float(to_hz(d["omega"][i])) if to_hz else float("nan")
            if "mesh_force" in stats:
                row["dynamic_mesh_force_N"] = float(stats["mesh_force"]["rms"][i])
            for name in names:
                unit = observable_unit(system, name)
                for stat in STATISTICS:
                    row[column_name(name, stat, unit)] = float(stats[name][stat][i])
            row.update({c: float(v) for c, v in zip(coeff_cols, d["coeffs"][i, :, dof])})
            rows.append(row)
        return rows, columns, units
    scales = getattr(system, "scales", None)
    columns = COORDINATE_COLUMNS + (SCALED_COLUMNS if scales is not None else []) + coeff_cols
    if scales is not None:
        units.update({"frequency_hz": "Hz", "mean_um": "µm", "rms_um": "µm"})
    for i in range(n):
        row = _common(d, i, mu)
        row.update(mean=float(d["mean"][i]), rms=float(d["rms"][i]), xmax=float(d["xmax"][i]), xmin=float(d["xmin"][i]))
        if scales is not None:
            row["frequency_hz"] = float(scales.omega_to_hz(d["omega"][i]))
            row["mean_um"] = float(scales.x_to_um(d["mean"][i]))
            row["rms_um"] = float(scales.x_to_um(d["rms"][i]))
        row.update({c: float(v) for c, v in zip(coeff_cols, d["coeffs"][i, :, dof])})
        rows.append(row)
    return rows, columns, units
