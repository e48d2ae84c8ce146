"""``hypoidjax sweep PRESET_OR_CONFIG --omega-min A --omega-max B --out DIR``: sequential sweep by time integration.

Each Ω starts from the end state of the previous one ([`hypoidjax.sequential_sweep`][]), so
jumps and coexisting solutions show as in the text's NI sweeps. Writes, as it goes (after every
``--chunk`` points, atomically):

- ``DIR/sweep.csv``: ``omega,mean,rms,xmax,xmin,period,impact,ok``, one row per finished Ω;
- ``DIR/sweep.state.json``: the sweep's inputs, the number of finished points and the end state,
  from which ``--resume`` continues exactly where an interrupted run stopped;

and ``DIR/sweep.png`` at the end.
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
    require_torsional,
    table_values,
)
from ._integration import add_integration_arguments, integration_options, integration_settings


CSV_COLUMNS = ["omega", "mean", "rms", "xmax", "xmin", "period", "impact", "ok"]
STATE_FILE = "sweep.state.json"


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


def _save(out, inputs, state) -> None:
    """sweep.csv first, then the state that says how many of its rows are final."""
    write_csv(out / "sweep.csv", state["rows"], CSV_COLUMNS)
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


def _cmd(args) -> int:
    from .. import frequency_grid, sequential_sweep
    from ..io.config import resolve_config
    from ..plotting.analysis import sweep_figure

    config = resolve_config(args.config)
    require_torsional(config, "sweep")
    s = config.settings("solver", table_values(args, "solver"))
    check_frequency_range(s)
    integration = integration_settings(args, config)
    options = integration_options(integration)
    if not args.step > 0:
        raise ValueError(f"--step got {args.step!r}; expected a number > 0 (dimensionless Ω step)")
    if args.chunk < 1:
        raise ValueError(f"--chunk got {args.chunk!r}; expected an integer >= 1")
    grid = frequency_grid(s["omega_min"], s["omega_max"], args.step, args.direction)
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
    while state["done"] < total:
        part = grid[state["done"] : state["done"] + chunk]
        n = len(part)
        padded = np.concatenate([part, np.full(chunk - n, part[-1])])  # one compiled shape for every chunk
        y0 = None if state["y"] is None else np.asarray(state["y"], float)
        res = sequential_sweep(config.system, padded, y0, options=options)
        state["rows"] += res.rows()[:n]
        state["poincare"] += np.asarray(res.poincare[:n]).tolist()
        state["y"] = np.asarray(res.y_final[n - 1]).tolist()
        state["done"] += n
        _save(out, inputs, state)
        progress(state["done"], total)
    sweep_figure(
        _plotted(state), out / "sweep.png", direction=args.direction, title=f"{config.source}: sweep {args.direction}"
    )
    n_bad = sum(str(r["ok"]) not in ("1", "True") for r in state["rows"])
    print(f"sweep: {total} points ({n_bad} failed) -> {out / 'sweep.csv'}")
    return 0 if n_bad == 0 else 1


def add_parser(sub) -> None:
    p = sub.add_parser(
        "sweep",
        help="sequential frequency sweep by time integration (CSV + plot, resumable)",
        description="Sequential sweep over the dimensionless mesh frequency Ω by time integration; "
        "each Ω starts from the end state of the previous one. Results are written after every "
        "--chunk points; --resume continues an interrupted run in the same --out.",
    )
    add_config_argument(p)
    add_out_argument(p)
    add_table_arguments(
        p,
        "solver",
        {"--omega-min": "omega_min", "--omega-max": "omega_max"},
        "frequency range (dimensionless Ω = ω/ωn)",
    )
    p.add_argument("--direction", choices=("up", "down"), default="up", help="sweep direction (default up)")
    p.add_argument("--step", type=float, default=0.01, help="step of the dimensionless frequency Ω (default 0.01)")
    p.add_argument(
        "--chunk", type=int, default=10, help="points per compiled call: results are saved after each (default 10)"
    )
    p.add_argument("--resume", action="store_true", help="continue the sweep saved in --out, skipping finished points")
    add_integration_arguments(p)
    add_cache_argument(p)
    add_quiet_argument(p)
    p.set_defaults(func=_cmd)
