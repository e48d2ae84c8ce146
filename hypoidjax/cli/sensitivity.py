"""``hypoidjax sensitivity PRESET_OR_CONFIG --out DIR [--at Ω ...]``: exact parameter sensitivities.

Differentiates response measures of the converged periodic solutions with respect to every
model parameter by the implicit function theorem ([`hypoidjax.sensitivity_report`][]): the
measures at each ``--at`` frequency, and with ``--omega-min/--omega-max`` the branch's
resonance peak, folds and period-doubling points. Writes

- ``DIR/sensitivities.csv``: ``response, parameter, value, derivative, normalised`` with
  normalised = (p/y) ∂y/∂p, one row per response and parameter;
- ``DIR/sensitivities.png``: the normalised sensitivities of the first response, ranked;
- ``DIR/run.json``: the inputs, each response's value and status, and the seconds taken.
"""

import time

import numpy as np

from ..io import prepare_output_dir, write_csv, write_json
from ._common import Progress, add_config_argument, add_out_argument, add_quiet_argument


COLUMNS = ["response", "parameter", "value", "derivative", "normalised"]


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "sensitivity",
        help="exact sensitivities of responses, peaks and bifurcation points to every parameter",
        description=__doc__.split("\n\n")[0],
    )
    add_config_argument(p)
    add_out_argument(p)
    p.add_argument(
        "--at",
        type=float,
        nargs="*",
        default=[],
        metavar="OMEGA",
        help="dimensionless frequencies Ω of fixed-frequency responses (default none)",
    )
    p.add_argument("--omega-min", type=float, default=None, help="branch start Ω for peak/fold/PD sensitivities")
    p.add_argument("--omega-max", type=float, default=None, help="branch end Ω")
    p.add_argument("--harmonics", type=int, default=12, help="harmonics R of the harmonic balance (default 12)")
    p.add_argument(
        "--measures",
        default="rms",
        help="comma-separated measures: rms, mean, max, min, ptp, amplitude "
        "(default rms; the first is used for the branch responses)",
    )
    p.add_argument(
        "--kinds", default="peak,fold,period-doubling", help="branch responses (default peak,fold,period-doubling)"
    )
    p.add_argument("--top", type=int, default=15, help="parameters shown in the bar chart (default 15)")
    add_quiet_argument(p)
    p.set_defaults(func=run)


def _check(args):
    from .._workflows.sensitivity import BIFURCATION_KINDS, MEASURES

    measures = tuple(m.strip() for m in args.measures.split(",") if m.strip())
    bad = [m for m in measures if m not in MEASURES]
    if bad or not measures:
        raise ValueError(
            f"--measures got {args.measures!r}; expected a comma-separated subset of {', '.join(MEASURES)}"
        )
    kinds = tuple(k.strip() for k in args.kinds.split(",") if k.strip())
    bad = [k for k in kinds if k not in ("peak", *BIFURCATION_KINDS)]
    if bad:
        raise ValueError(f"--kinds got {bad}; expected among peak, {', '.join(BIFURCATION_KINDS)}")
    rng = None
    if (args.omega_min is None) != (args.omega_max is None):
        raise ValueError("--omega-min and --omega-max go together")
    if args.omega_min is not None:
        if not 0 < args.omega_min < args.omega_max:
            raise ValueError(f"--omega-min/--omega-max got {args.omega_min}, {args.omega_max}; expected 0 < min < max")
        rng = (args.omega_min, args.omega_max)
    if not args.at and rng is None:
        raise ValueError("give --at OMEGA ... and/or --omega-min/--omega-max: nothing to differentiate")
    if any(not w > 0 for w in args.at):
        raise ValueError(f"--at got {args.at}; expected frequencies > 0")
    if args.harmonics < 1:
        raise ValueError(f"--harmonics got {args.harmonics}; expected >= 1")
    return measures, kinds, rng


def ranked_bar_chart(path, rows, response: str, top: int = 15):
    """Horizontal bar chart of the normalised sensitivities of `response`, largest first."""
    from hypoidjax.plotting._figure import new_figure

    from ..io import atomic_write

    sel = [r for r in rows if r["response"] == response and np.isfinite(r["normalised"])]
    sel = sorted(sel, key=lambda r: -abs(r["normalised"]))[:top]
    fig, axes = new_figure(1, 1, size=(6.5, 0.35 * max(len(sel), 3) + 1.2))
    ax = axes[0, 0]
    names = [r["parameter"] for r in sel][::-1]
    vals = [r["normalised"] for r in sel][::-1]
    ax.barh(names, vals, color=["tab:red" if v > 0 else "tab:blue" for v in vals])
    ax.axvline(0.0, color="k", lw=0.8)
    ax.set_xlabel(f"normalised sensitivity (p/y) ∂y/∂p of {response}")
    ax.set_title(f"{response}: parameters ranked by |normalised sensitivity|")
    fig.tight_layout()
    atomic_write(path, lambda f: fig.savefig(f, format="png", dpi=110), binary=True)


def run(args) -> int:
    from .._workflows.sensitivity import sensitivity_report
    from ..io.config import resolve_config

    measures, kinds, rng = _check(args)
    out = prepare_output_dir(args.out)
    config = resolve_config(args.config)
    system = config.system
    progress = Progress("sensitivity", quiet=args.quiet)
    t0 = time.perf_counter()
    say = (lambda msg: None) if args.quiet else (lambda msg: progress.stream.write(f"sensitivity: {msg}\n"))
    rows, summary = sensitivity_report(
        system,
        at=tuple(args.at),
        omega_range=rng,
        harmonics=args.harmonics,
        measures=measures,
        kinds=kinds,
        progress=say,
    )
    write_csv(out / "sensitivities.csv", rows, COLUMNS)
    if rows:
        ranked_bar_chart(out / "sensitivities.png", rows, rows[0]["response"], args.top)
    record = {
        "config": args.config,
        "at": list(args.at),
        "omega_range": list(rng) if rng else None,
        "harmonics": args.harmonics,
        "measures": list(measures),
        "kinds": list(kinds),
        "seconds": time.perf_counter() - t0,
        **summary,
    }
    write_json(out / "run.json", record)
    failed = [k for k, v in summary["responses"].items() if "error" in v]
    if not args.quiet:
        print(
            f"sensitivity: {len(rows)} rows in {out / 'sensitivities.csv'}" + (f"; failed: {failed}" if failed else "")
        )
    return 1 if failed else 0
