"""``hypoidjax sweep PRESET_OR_CONFIG --omega-min A --omega-max B --out DIR``: sequential sweep by time integration.

Writes ``DIR/sweep.csv`` (``omega,mean,rms,xmax,xmin,period,impact,ok``) and ``DIR/sweep.png``.
Integrates the dimensionless model (x̃, t̃, Ω) with [`hypoidjax.sequential_sweep`][].
"""

from ..io import prepare_output_dir, write_csv
from ._common import Progress, add_config_argument, add_out_argument, add_quiet_argument
from ._integration import add_integration_arguments, integration_kwargs


CSV_COLUMNS = ["omega", "mean", "rms", "xmax", "xmin", "period", "impact", "ok"]


def _cmd(args) -> int:
    from .. import frequency_grid, sequential_sweep
    from ..io.config import load_config
    from ..plotting.analysis import sweep_figure

    model, opts = load_config(args.config)
    omin = args.omega_min if args.omega_min is not None else opts.get("omega_min")
    omax = args.omega_max if args.omega_max is not None else opts.get("omega_max")
    if omin is None or omax is None:
        raise ValueError("--omega-min and --omega-max are required (or [solver] omega_min/omega_max)")
    grid = frequency_grid(omin, omax, args.step, args.direction)
    out = prepare_output_dir(args.out)
    chunk = max(1, min(len(grid), args.chunk))
    res = sequential_sweep(
        model,
        grid,
        **integration_kwargs(args),
        chunk_size=chunk,
        callback=Progress(f"sweep {args.direction}", quiet=args.quiet),
    )
    rows = res.rows()
    write_csv(out / "sweep.csv", rows, CSV_COLUMNS)
    sweep_figure(res, out / "sweep.png", direction=args.direction, title=f"{args.config}: sweep {args.direction}")
    n_bad = sum(not r["ok"] for r in rows)
    print(f"sweep: {len(rows)} points ({n_bad} failed) -> {out / 'sweep.csv'}")
    return 0 if n_bad == 0 else 1


def add_parser(sub) -> None:
    p = sub.add_parser("sweep", help="sequential frequency sweep by time integration (CSV + plot)")
    add_config_argument(p)
    add_out_argument(p)
    p.add_argument("--direction", choices=("up", "down"), default="up", help="sweep direction (default up)")
    p.add_argument("--omega-min", type=float, default=None, help="low end of Ω, dimensionless")
    p.add_argument("--omega-max", type=float, default=None, help="high end of Ω, dimensionless")
    p.add_argument("--step", type=float, default=0.01, help="Ω step (default 0.01)")
    p.add_argument("--chunk", type=int, default=10, help="points per compiled call (progress granularity)")
    add_integration_arguments(p)
    add_quiet_argument(p)
    p.set_defaults(func=_cmd)
