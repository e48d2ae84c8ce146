"""``hypoidjax frf PRESET_OR_CONFIG --out DIR``: the period-ν frequency response by HBM + continuation.

Writes ``DIR/branch.csv`` (one row per continuation point), ``DIR/frf.png`` and
``DIR/run.json`` (inputs, the resolved model and how derived values were obtained, compile and
solve seconds, the compilation-cache status, result, located bifurcations and the peak).
``--dump-config`` prints the full resolved configuration as TOML instead of computing.
"""

import sys
import threading

import numpy as np

from ..io import prepare_output_dir, to_jsonable, write_csv, write_json
from ._common import (
    add_cache_argument,
    add_config_argument,
    add_quiet_argument,
    add_table_arguments,
    cache_record,
    check_frequency_range,
    check_typed_values,
    frequency_range,
    table_values,
)


FLAGS = {
    "--harmonics": "harmonics",
    "--samples": "samples",
    "--subharmonic": "subharmonic",
    "--formulation": "formulation",
    "--omega-min": "omega_min",
    "--omega-max": "omega_max",
    "--hz-min": "hz_min",
    "--hz-max": "hz_max",
    "--max-points": "max_points",
    "--step": "step",
    "--tol": "tol",
}


def bifurcation_records(branch, to_hz=None) -> list[dict]:
    """The located bifurcations of `branch` as JSON-serialisable dicts (with the frequency in Hz
    when `to_hz`, a function Ω → Hz, is given)."""
    out = []
    for p in branch.bifurcations():
        if hasattr(p, "to_dict"):
            rec = to_jsonable(p.to_dict())
        else:
            index, kind, omega = p
            rec = {"index": int(index), "kind": str(kind), "omega": float(omega)}
        if to_hz is not None:
            rec["frequency_hz"] = float(to_hz(rec["omega"]))
        out.append(rec)
    return out


def _continuation_kwargs(s: dict) -> dict:
    keys = ("harmonics", "samples", "subharmonic", "formulation", "max_points", "step", "min_step", "max_step")
    return {k: s[k] for k in keys} | {"newton_steps": s["newton_steps"], "tol": s["tol"]}


def _timed_branch(system, s: dict):
    """The branch and ``{"compile_s", "solve_s", ...}`` from one ahead-of-time compiled run."""
    import hypoidjax as hj

    return hj.timed_continuation(system, s["omega_min"], s["omega_max"], **_continuation_kwargs(s))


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

    check_frequency_range(s)
    try:
        hj.HarmonicBalance(s["harmonics"], s["samples"], s["subharmonic"])
    except ValueError as e:
        for flag, key in FLAGS.items():
            name = {"harmonics": "n_harmonics", "samples": "n_samples"}.get(key, key)
            if f"({name}=" in str(e):
                raise ValueError(f"{flag} / config key 'solver.{key}': {e}") from None
        raise


def _solved_system(config):
    """The system the harmonic balance solves, and a note on any change made to it."""
    system = config.system
    if hasattr(system, "time_invariant") and config.kind == "geared-rotor":
        return system.time_invariant(), "harmonic balance on the time-invariant (roller-pass averaged) supports"
    return system, None


def _observable_stats(system, branch):
    from .._solvers.observables import branch_statistics

    return branch_statistics(system, branch)


def _prefetch_plotting() -> threading.Thread:
    """Import matplotlib's figure machinery in a background thread (joined before plotting).

    The import (about 0.6 s) then overlaps the loading and the run of the compiled branch,
    which release the GIL (repeated runs beside CI: 5.9 -> 5.1 s wall, mean of three each,
    noisy).
    """

    def load():
        import matplotlib.backends.backend_agg  # noqa: F401
        import matplotlib.figure  # noqa: F401

    thread = threading.Thread(target=load, name="hypoidjax-prefetch-matplotlib", daemon=True)
    thread.start()
    return thread


def run_frf(spec: str, out, *, given: dict | None = None, cache: dict | None = None, progress=None) -> dict:
    """Compute and write the branch of `spec` (preset or TOML path) into folder `out`.

    `given` holds the ``[solver]`` keys typed on the command line (they override the config).
    Returns the run record, also written as ``out/run.json``.
    """
    import hypoidjax as hj

    from ..io.config import resolve_config
    from ..io.tables import branch_table, frequency_to_hz, has_observables
    from ..plotting.frf import frf_figure, observable_frf_figure

    config = resolve_config(spec)
    system, note = _solved_system(config)
    given = given or {}
    s = config.settings("solver", given)
    frequency_range(system, s, given)
    _check_settings(s)
    physical = has_observables(system)
    out = prepare_output_dir(out)
    if progress is not None:
        progress(f"frf {spec}: compiling and continuing over Ω in [{s['omega_min']:.6g}, {s['omega_max']:.6g}] ...")
    plotting = _prefetch_plotting()
    branch, timing = _timed_branch(system, s)
    plotting.join()
    stats = _observable_stats(system, branch) if physical and len(branch) else None
    rows, columns, units = branch_table(branch, system, stats)
    write_csv(out / "branch.csv", rows, columns)
    nu, r = s["subharmonic"], s["harmonics"]
    title = f"{config.source}: period-{nu}, R = {r}"
    if stats is not None:
        observable_frf_figure(branch, rows, out / "frf.png", title=title)
    else:
        frf_figure(branch, out / "frf.png", title=title, scales=getattr(system, "scales", None))
    s["samples"] = branch.hb.n_samples
    to_hz = frequency_to_hz(system)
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
        # the wall time the compiles took: the multipliers' and the locator's programs are
        # compiled in threads beside the loop's (`compile_seconds` counts all three in full)
        "compile_wall_seconds": timing["compile_s"] - timing.get("overlap_s", 0.0),
        "solve_seconds": timing["solve_s"],
        "locate_seconds": timing.get("locate_s"),
        # seconds of the other programs' compiles that ran beside the loop's (counted in both)
        "overlap_seconds": timing.get("overlap_s"),
        "compilation_cache": cache_record(cache),
        "result": branch.result_message(),
        "turning_points": branch.turning_points(),
        "bifurcations": bifurcation_records(branch, to_hz),
        "peak": _peak(branch, getattr(system, "scales", None)),
        "units": units,
    }
    if note:
        record["note"] = note
    unresolved = branch.floquet_unresolved()
    omega = np.asarray(branch.omega)  # read on the host: no eager device indexing
    if unresolved.size:  # stable = False there by default, not by analysis
        record["floquet_unresolved_omega"] = [float(omega[i]) for i in unresolved]
    if stats is not None and "mesh_force" in stats and len(branch):
        i = int(np.argmax(stats["mesh_force"]["rms"]))
        record["peak_dynamic_mesh_force"] = {
            "omega": float(omega[i]),
            "mesh_frequency_hz": float(to_hz(omega[i])) if to_hz else None,
            "dynamic_mesh_force_N": float(stats["mesh_force"]["rms"][i]),
        }
    write_json(out / "run.json", record)
    return record


def _cmd(args) -> int:
    from hypoidjax.io.config import resolve_config

    given = table_values(args, "solver")
    check_typed_values(given)
    if args.dump_config:
        config = resolve_config(args.config)
        print(config.to_toml(solver=given))
        return 0
    if args.out is None:
        raise ValueError("--out DIR is required (unless --dump-config)")
    say = None if args.quiet else (lambda text: print(text, file=sys.stderr, flush=True))
    rec = run_frf(args.config, args.out, given=given, cache=args.cache, progress=say)
    print(
        f"frf {args.config}: {rec['points']} points, result {rec['result']}, "
        f"compile {rec['compile_wall_seconds']:.2f} s, solve {rec['solve_seconds']:.3f} s; wrote {args.out}"
    )
    if rec.get("floquet_unresolved_omega"):
        print(
            f"warning: the stability of {len(rec['floquet_unresolved_omega'])} points is unresolved (more switch "
            "crossings per period than the Floquet propagator resolves; raise floquet_steps); see run.json",
            file=sys.stderr,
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
