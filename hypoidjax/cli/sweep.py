"""``hypoidjax sweep PRESET_OR_CONFIG --omega-min A --omega-max B --out DIR``: sequential sweep by time integration.

Each frequency starts from the end state of the previous one, so jumps and coexisting
solutions show as in the text's NI sweeps. Writes, as it goes (after every ``--chunk`` points,
atomically):

- ``DIR/sweep.csv``, one row per finished frequency:
  - the dimensionless torsional pair ([`hypoidjax.sequential_sweep`][]):
    ``omega,mean,rms,xmax,xmin,period,impact,ok``;
  - a system with physical observables (the geared rotor, the drivelines):
    ``omega,mesh_frequency_hz,dynamic_mesh_force_N,dynamic_mesh_force_max_N``, the mean, RMS
    (of signal − mean), max and min of every observable with its unit in the name, as in
    ``branch.csv`` (``mesh_force_mean_N``, ``bearing2_axial_rms_N``, ``dte_rms_m``, ...), then
    ``period,impact,ok``;
- ``DIR/sweep.state.json``: the sweep's inputs, the number of finished points and the end state,
  from which ``--resume`` continues exactly where an interrupted run stopped;

and ``DIR/sweep.png`` at the end. ``--hz-min``/``--hz-max``/``--hz-step`` give the grid in mesh
frequency [Hz] for models with physical scales.
"""

import json
from types import SimpleNamespace

import numpy as np

from ..io import prepare_output_dir, read_csv, to_jsonable, write_csv, write_json
from ._common import (
    Progress,
    add_cache_argument,
    add_config_argument,
    add_out_argument,
    add_quiet_argument,
    add_table_arguments,
    check_frequency_range,
    check_hz_range,
    check_typed_values,
    frequency_from_hz,
    frequency_range,
    has_mesh_observables,
    table_values,
)
from ._integration import add_integration_arguments, integration_options, integration_settings, observed_steady_state


CSV_COLUMNS = ["omega", "mean", "rms", "xmax", "xmin", "period", "impact", "ok"]
STATE_FILE = "sweep.state.json"


ROTOR_TAIL = ["period", "impact", "ok"]


def _inputs(config, grid, integration, direction) -> dict:
    """What a resumed sweep must share with the run it continues."""
    return to_jsonable(
        {"model": config.model_table(), "grid": list(grid), "integration": integration, "direction": direction}
    )


def _load_state(out, inputs) -> dict:
    """The saved state of an earlier run of the same sweep in `out` (``done = 0`` when none)."""
    path = out / STATE_FILE
    if not path.is_file():
        return {"done": 0, "rows": [], "poincare": [], "y": None}
    try:
        state = json.loads(path.read_text(encoding="utf-8"))
        saved, done = state["inputs"], int(state["done"])
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise ValueError(f"--resume: cannot read '{path}' ({e}); rerun without --resume") from None
    differ = [k for k in inputs if saved.get(k) != inputs[k]]
    if differ:
        raise ValueError(
            f"--resume: '{path}' belongs to a different sweep (differs in: {', '.join(differ)}); "
            "rerun without --resume or choose another --out"
        )
    rows = read_csv(out / "sweep.csv")[:done]
    if len(rows) != done or len(state["poincare"]) != done:
        raise ValueError(f"--resume: '{out / 'sweep.csv'}' does not match '{path}'; rerun without --resume")
    return {"done": done, "rows": rows, "poincare": state["poincare"], "y": state["y"]}


def _save(out, inputs, state, columns) -> None:
    """sweep.csv first, then the state that says how many of its rows are final."""
    write_csv(out / "sweep.csv", state["rows"], columns)
    write_json(out / STATE_FILE, {"inputs": inputs, **{k: state[k] for k in ("done", "poincare", "y")}})


def _plotted(state):
    """The fields `hypoidjax.plotting.analysis.plot_sweep` reads, from the saved rows."""
    rows = state["rows"]
    ok = np.array([str(r["ok"]) in ("1", "True") for r in rows], bool)
    return SimpleNamespace(
        omega=np.array([float(r["omega"]) for r in rows]),
        rms=np.array([float(r["rms"]) for r in rows]),
        ok=ok,
        poincare=np.asarray(state["poincare"], float).reshape(len(rows), -1, 2),
    )


def _pair_chunk(system, part, y0, options, chunk, on_point):
    """Rows, Poincaré points and end state of the points `part` of the dimensionless pair (one
    compiled scan; `on_point` is not called)."""
    from .. import sequential_sweep

    n = len(part)
    padded = np.concatenate([part, np.full(chunk - n, part[-1])])  # one compiled shape for every chunk
    res = sequential_sweep(system, padded, y0, options=options)
    return res.rows()[:n], np.asarray(res.poincare[:n]).tolist(), np.asarray(res.y_final[n - 1]).tolist()


def observable_row(system, omega, stats, period, impact, ok) -> dict:
    """One ``sweep.csv`` row of a system with observables (SI; columns as ``branch.csv``)."""
    from .. import IMPACT_NAMES, period_label
    from ..io.tables import STATISTICS, column_name, observable_unit

    mf = stats["mesh_force"]
    row = {
        "omega": float(omega),
        "mesh_frequency_hz": float(system.omega_to_hz(omega)),
        "dynamic_mesh_force_N": float(mf["rms"]),
        "dynamic_mesh_force_max_N": float(mf["peak"]),
    }
    for name in sorted(stats):
        unit = observable_unit(system, name)
        row.update({column_name(name, k, unit): float(stats[name][k]) for k in STATISTICS})
    return row | {"period": period_label(period), "impact": IMPACT_NAMES[int(impact)], "ok": bool(ok)}


def _observable_chunk(system, part, y0, options, chunk, on_point):
    """The same for a system with observables, one compiled steady state per point, calling
    ``on_point(k)`` after the k-th; after a failed point the next starts from the last good state."""
    rows, poincare, y = [], [], y0
    for k, omega in enumerate(part, 1):
        ss, stats, period, impact, pts = observed_steady_state(system, float(omega), y, options)
        ok = bool(ss.ok)
        rows.append(observable_row(system, float(omega), stats, period, impact, ok))
        poincare.append(np.asarray(pts).tolist())
        if ok:
            y = np.asarray(ss.y_final)
        on_point(k)
    return rows, poincare, None if y is None else np.asarray(y).tolist()


def _step(args, system) -> float:
    """The Ω step: ``--hz-step`` converted, or ``--step``."""
    if args.hz_step is not None:
        return frequency_from_hz(system, args.hz_step, "--hz-step")
    return 0.01 if args.step is None else args.step  # a typed --step is checked in `_cmd`


def _cmd(args) -> int:
    from .. import frequency_grid
    from ..io.config import resolve_config
    from ..plotting.analysis import sweep_figure
    from ..plotting.rotor import observable_sweep_figure

    given = table_values(args, "solver")
    check_typed_values(
        given,
        hz_step=(args.hz_step, "a mesh frequency > 0 Hz"),
        step=(args.step, "a number > 0 (dimensionless Ω step)"),
        chunk=(args.chunk, "an integer >= 1"),
    )
    config = resolve_config(args.config)
    physical = has_mesh_observables(config)
    s = config.settings("solver", given)
    check_hz_range(s)
    frequency_range(config.system, s, given)
    check_frequency_range(s)
    integration = integration_settings(args, config)
    options = integration_options(integration)
    step = _step(args, config.system)
    grid = frequency_grid(s["omega_min"], s["omega_max"], step, args.direction)
    out = prepare_output_dir(args.out)
    args.interrupt_hint = f"the finished points are saved in '{out}'; rerun with --resume to continue"
    inputs = _inputs(config, grid, integration, args.direction)
    state = _load_state(out, inputs) if args.resume else {"done": 0, "rows": [], "poincare": [], "y": None}
    total, chunk = len(grid), min(args.chunk, len(grid))
    progress = Progress(f"sweep {args.direction}", quiet=args.quiet)
    if not args.quiet and state["done"]:
        progress.stream.write(f"sweep: resuming after {state['done']}/{total} finished points\n")
    elif not args.quiet and not args.resume and (out / STATE_FILE).is_file():
        progress.stream.write(f"sweep: replacing the sweep saved in '{out}' (--resume would continue it)\n")
    run_chunk = _observable_chunk if physical else _pair_chunk
    while state["done"] < total:
        part = grid[state["done"] : state["done"] + chunk]
        y0 = None if state["y"] is None else np.asarray(state["y"], float)

        def on_point(k, done=state["done"]):  # the last point's line comes after the save
            if done + k < total:
                progress(done + k, total)

        rows, poincare, state["y"] = run_chunk(config.system, part, y0, options, chunk, on_point)
        state["rows"] += rows
        state["poincare"] += poincare
        state["done"] += len(part)
        _save(out, inputs, state, list(state["rows"][0]) if physical else CSV_COLUMNS)
        progress(state["done"], total)
    title = f"{config.source}: sweep {args.direction}"
    if physical:
        observable_sweep_figure(state["rows"], out / "sweep.png", direction=args.direction, title=title)
    else:
        sweep_figure(_plotted(state), out / "sweep.png", direction=args.direction, title=title)
    n_bad = sum(str(r["ok"]) not in ("1", "True") for r in state["rows"])
    print(f"sweep: {total} points ({n_bad} failed) -> {out / 'sweep.csv'}")
    return 0 if n_bad == 0 else 1


def add_parser(sub) -> None:
    p = sub.add_parser(
        "sweep",
        help="sequential frequency sweep by time integration (CSV + plot, resumable)",
        description="Sequential sweep over the mesh frequency by time integration; each frequency "
        "starts from the end state of the previous one. The range is the dimensionless Ω "
        "(--omega-min/--omega-max, --step) or, for models with physical scales (geared rotors, "
        "[physical] or [scales] configs), the mesh frequency in Hz (--hz-min/--hz-max, --hz-step). "
        "Geared rotors report the dynamic mesh force [N], bearing reactions and DTE per point. "
        "Results are written after every --chunk points; --resume continues an interrupted run "
        "in the same --out.",
    )
    add_config_argument(p)
    add_out_argument(p)
    add_table_arguments(
        p,
        "solver",
        {"--omega-min": "omega_min", "--omega-max": "omega_max", "--hz-min": "hz_min", "--hz-max": "hz_max"},
        "frequency range (dimensionless Ω = ω/ωn, or mesh frequency in Hz where the model has physical scales)",
    )
    p.add_argument("--direction", choices=("up", "down"), default="up", help="sweep direction (default up)")
    p.add_argument("--step", type=float, default=None, help="step of the dimensionless frequency Ω (default 0.01)")
    p.add_argument(
        "--hz-step",
        type=float,
        default=None,
        metavar="HZ",
        help="step of the mesh frequency [Hz] (models with physical scales; replaces --step)",
    )
    p.add_argument(
        "--chunk", type=int, default=10, help="points per compiled call: results are saved after each (default 10)"
    )
    p.add_argument("--resume", action="store_true", help="continue the sweep saved in --out, skipping finished points")
    add_integration_arguments(p)
    add_cache_argument(p)
    add_quiet_argument(p)
    p.set_defaults(func=_cmd)
