"""``hypoidjax frf PRESET_OR_CONFIG --out DIR``: the period-ν frequency response by HBM + continuation.

Writes ``DIR/branch.csv`` (one row per continuation point), ``DIR/frf.png`` and
``DIR/run.json`` (inputs, the resolved model and how derived values were obtained, compile and
solve seconds, the compilation-cache status, result, located bifurcations and the peak).
``--dump-config`` prints the full resolved configuration as TOML instead of computing.
"""

import sys
import time

import numpy as np

from ..io import prepare_output_dir, to_jsonable, write_csv, write_json
from ._common import (
    add_cache_argument,
    add_config_argument,
    add_quiet_argument,
    add_table_arguments,
    compilation_cache,
    table_values,
)


BRANCH_COLUMNS = [
    "omega",
    "mean",
    "rms",
    "stable",
    "xmax",
    "xmin",
    "max_abs_multiplier",
    "bifurcation",
    "newton_iterations",
    "converged",
]
PHYSICAL_COLUMNS = ["frequency_hz", "mean_um", "rms_um"]
FLAGS = {
    "--harmonics": "harmonics",
    "--samples": "samples",
    "--subharmonic": "subharmonic",
    "--formulation": "formulation",
    "--omega-min": "omega_min",
    "--omega-max": "omega_max",
    "--max-points": "max_points",
    "--step": "step",
    "--tol": "tol",
}


def branch_rows(branch, scales=None) -> tuple[list[dict], list[str]]:
    """The ``branch.csv`` rows and columns: summaries, the same in Hz and µm when `scales`
    ([`hypoidjax.DimensionalScales`][]) are known, then the coefficients of the output DOF."""
    d = branch.to_numpy()
    mu = np.abs(d["multipliers"])
    dof = branch.dof
    ncoef = d["coeffs"].shape[1]
    columns = BRANCH_COLUMNS + (PHYSICAL_COLUMNS if scales is not None else []) + [f"x{j}" for j in range(ncoef)]
    rows = []
    for i in range(len(d["omega"])):
        row = dict(
            omega=float(d["omega"][i]),
            mean=float(d["mean"][i]),
            rms=float(d["rms"][i]),
            stable=bool(d["stable"][i]),
            xmax=float(d["xmax"][i]),
            xmin=float(d["xmin"][i]),
            max_abs_multiplier=float(mu[i, 0]) if mu.shape[1] else float("nan"),
            bifurcation=d["label"][i],
            newton_iterations=int(d["iterations"][i]),
            converged=bool(d["converged"][i]),
        )
        if scales is not None:
            row["frequency_hz"] = float(scales.omega_to_hz(d["omega"][i]))
            row["mean_um"] = float(scales.x_to_um(d["mean"][i]))
            row["rms_um"] = float(scales.x_to_um(d["rms"][i]))
        row.update({f"x{j}": float(v) for j, v in enumerate(d["coeffs"][i, :, dof])})
        rows.append(row)
    return rows, columns


def bifurcation_records(branch) -> list[dict]:
    """The located bifurcations of `branch` as JSON-serialisable dicts."""
    out = []
    for p in branch.bifurcations():
        if hasattr(p, "to_dict"):
            out.append(to_jsonable(p.to_dict()))
        else:
            index, kind, omega = p
            out.append({"index": int(index), "kind": str(kind), "omega": float(omega)})
    return out


def _continuation_kwargs(s: dict) -> dict:
    keys = ("harmonics", "samples", "subharmonic", "formulation", "max_points", "step", "min_step", "max_step")
    return {k: s[k] for k in keys} | {"newton_steps": s["newton_steps"], "tol": s["tol"]}


def _timed_branch(system, s: dict):
    """The branch and ``{"compile_s", "solve_s"}``.

    Runs the continuation twice: the first call compiles and solves, the second only solves,
    so compile and solve time are reported separately.
    """
    import hypoidjax as hj

    kw = _continuation_kwargs(s)
    t0 = time.perf_counter()
    branch = hj.continuation(system, s["omega_min"], s["omega_max"], **kw)
    branch.omega.block_until_ready()
    t1 = time.perf_counter()
    branch = hj.continuation(system, s["omega_min"], s["omega_max"], **kw)
    branch.omega.block_until_ready()
    t2 = time.perf_counter()
    return branch, {"compile_s": max(0.0, (t1 - t0) - (t2 - t1)), "solve_s": t2 - t1}


def _peak(branch, scales) -> dict | None:
    if not len(branch):
        return None
    p = branch.peak() if hasattr(branch, "peak") else None
    if p is not None:
        peak = {"omega": float(p.omega), "rms": float(p.rms)}
    else:
        d = branch.to_numpy()
        i = int(np.argmax(d["rms"]))
        peak = {"omega": float(d["omega"][i]), "rms": float(d["rms"][i])}
    if scales is not None:
        peak["frequency_hz"] = float(scales.omega_to_hz(peak["omega"]))
        peak["rms_um"] = float(scales.x_to_um(peak["rms"]))
    return peak


def _check_settings(s: dict) -> None:
    import hypoidjax as hj

    if not s["omega_max"] > s["omega_min"] > 0:
        raise ValueError(
            f"--omega-min / --omega-max (config [solver] omega_min, omega_max) got {s['omega_min']!r}, "
            f"{s['omega_max']!r}; expected 0 < omega_min < omega_max"
        )
    try:
        hj.HarmonicBalance(s["harmonics"], s["samples"], s["subharmonic"])
    except ValueError as e:
        for flag, key in FLAGS.items():
            name = {"harmonics": "n_harmonics", "samples": "n_samples"}.get(key, key)
            if f"({name}=" in str(e):
                raise ValueError(f"{flag} / config key 'solver.{key}': {e}") from None
        raise


def run_frf(spec: str, out, *, given: dict | None = None, cache: dict | None = None, progress=None) -> dict:
    """Compute and write the branch of `spec` (preset or TOML path) into folder `out`.

    `given` holds the ``[solver]`` keys typed on the command line (they override the config).
    Returns the run record, also written as ``out/run.json``.
    """
    import hypoidjax as hj
    from hypoidjax.io.config import resolve_config
    from hypoidjax.plotting.frf import frf_figure

    config = resolve_config(spec)
    if config.kind != "torsional":
        raise ValueError(f"{spec!r}: `hypoidjax frf` is not yet supported for geared-rotor systems")
    s = config.settings("solver", given)
    _check_settings(s)
    out = prepare_output_dir(out)
    if progress is not None:
        progress(f"frf {spec}: compiling and continuing over Ω in [{s['omega_min']}, {s['omega_max']}] ...")
    branch, timing = _timed_branch(config.system, s)
    scales = getattr(config.system, "scales", None)
    rows, columns = branch_rows(branch, scales)
    write_csv(out / "branch.csv", rows, columns)
    nu, r = s["subharmonic"], s["harmonics"]
    frf_figure(branch, out / "frf.png", title=f"{config.source}: period-{nu}, R = {r}", scales=scales)
    s["samples"] = branch.hb.n_samples
    record = {
        "version": hj.__version__,
        "config": spec,
        **config.record(),
        "solver": s,
        "harmonics": r,
        "samples": s["samples"],
        "subharmonic": nu,
        "omega_min": s["omega_min"],
        "omega_max": s["omega_max"],
        "points": len(branch),
        "compile_seconds": timing["compile_s"],
        "solve_seconds": timing["solve_s"],
        "compilation_cache": cache,
        "result": branch.result_message(),
        "turning_points": branch.turning_points(),
        "bifurcations": bifurcation_records(branch),
        "peak": _peak(branch, scales),
    }
    write_json(out / "run.json", record)
    return record


def _cmd(args) -> int:
    from hypoidjax.io.config import resolve_config

    given = table_values(args, "solver")
    if args.dump_config:
        config = resolve_config(args.config)
        print(config.to_toml(solver=given))
        return 0
    if args.out is None:
        raise ValueError("--out DIR is required (unless --dump-config)")
    say = None if args.quiet else (lambda text: print(text, file=sys.stderr, flush=True))
    rec = run_frf(args.config, args.out, given=given, cache=compilation_cache(args), progress=say)
    print(
        f"frf {args.config}: {rec['points']} points, result {rec['result']}, "
        f"compile {rec['compile_seconds']:.2f} s, solve {rec['solve_seconds']:.3f} s; wrote {args.out}"
    )
    return 0 if rec["result"] == "successful" else 1


def add_parser(sub) -> None:
    p = sub.add_parser(
        "frf",
        help="frequency response by harmonic balance and arc-length continuation",
        description="Continue the period-ν harmonic-balance solution over the dimensionless mesh "
        "frequency Ω = ω/ωn; writes branch.csv, frf.png and run.json under --out. Options "
        "override the config's [solver] table, which overrides the defaults shown.",
    )
    add_config_argument(p)
    p.add_argument(
        "--out",
        metavar="DIR",
        default=None,
        help="output folder (required unless --dump-config); created before computing, files written atomically",
    )
    p.add_argument("--dump-config", action="store_true", help="print the full resolved configuration (TOML) and exit")
    add_table_arguments(p, "solver", FLAGS, "harmonic balance and continuation (config [solver])")
    add_cache_argument(p)
    add_quiet_argument(p)
    p.set_defaults(func=_cmd)
