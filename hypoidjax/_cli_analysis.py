"""``hypoidjax sweep`` and ``hypoidjax simulate``: time-integration commands (issue 3).

- ``hypoidjax sweep PRESET_OR_CONFIG --direction up|down --omega-min A --omega-max B --step S
  --out DIR`` writes ``DIR/sweep.csv`` (``omega,mean,rms,xmax,xmin,period,impact,ok``) and
  ``DIR/sweep.png``.
- ``hypoidjax simulate PRESET_OR_CONFIG --omega W --out DIR`` writes ``DIR/summary.json``
  (``period``, ``impact``, ``mean``, ``rms``, ``lyapunov``, ...) and ``phase_plane.png``,
  ``poincare.png``, ``spectrum.png``.

Both integrate the dimensionless model (x̃, t̃, Ω) with [`hypoidjax.steady_state`][].
"""

import csv
import json
import pathlib
import sys


CSV_COLUMNS = ["omega", "mean", "rms", "xmax", "xmin", "period", "impact", "ok"]


class _Progress:
    """A one-line progress bar on a terminal (stderr), silent otherwise."""

    def __init__(self, label: str):
        self.label = label
        self.tty = sys.stderr.isatty()

    def __call__(self, done: int, total: int) -> None:
        if not self.tty:
            return
        width = 30
        fill = int(width * done / total)
        sys.stderr.write(f"\r{self.label} [{'#' * fill}{'.' * (width - fill)}] {done}/{total}")
        if done == total:
            sys.stderr.write("\n")
        sys.stderr.flush()


def _integration_kwargs(args) -> dict:
    return dict(
        n_transient=args.transient,
        n_record=args.record,
        samples_per_period=args.samples,
        rtol=args.rtol,
        atol=args.rtol,
    )


def _sweep(args) -> int:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from . import frequency_grid, sequential_sweep
    from .io.config import load_config
    from .plotting.analysis import plot_sweep

    model, opts = load_config(args.config)
    omin = args.omega_min if args.omega_min is not None else opts.get("omega_min")
    omax = args.omega_max if args.omega_max is not None else opts.get("omega_max")
    if omin is None or omax is None:
        raise ValueError("--omega-min and --omega-max are required (or [solver] omega_min/omega_max)")
    grid = frequency_grid(omin, omax, args.step, args.direction)
    chunk = max(1, min(len(grid), args.chunk))
    res = sequential_sweep(
        model, grid, **_integration_kwargs(args), chunk_size=chunk, callback=_Progress(f"sweep {args.direction}")
    )
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows = res.rows()
    with open(out / "sweep.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=CSV_COLUMNS)
        w.writeheader()
        for r in rows:
            w.writerow({k: (f"{v:.10g}" if isinstance(v, float) else v) for k, v in r.items()})
    fig, ax = plt.subplots(figsize=(7, 4))
    plot_sweep(res, label=f"sweep {args.direction}", ax=ax)
    ax.set_title(f"{args.config}: sweep {args.direction}")
    fig.tight_layout()
    fig.savefig(out / "sweep.png", dpi=120)
    plt.close(fig)
    n_bad = sum(not r["ok"] for r in rows)
    print(f"sweep: {len(rows)} points ({n_bad} failed) -> {out / 'sweep.csv'}")
    return 0 if n_bad == 0 else 1


def _simulate(args) -> int:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from . import IMPACT_NAMES, lyapunov_exponent, period_label, spectrum, steady_state, summarise
    from .io.config import load_config
    from .plotting.analysis import plot_phase_plane, plot_poincare, plot_spectrum

    model, _ = load_config(args.config)
    if not args.omega > 0:
        raise ValueError(f"--omega got {args.omega!r}; expected a number > 0")
    progress = _Progress("simulate")
    ss = steady_state(model, args.omega, **_integration_kwargs(args))
    progress(1, 2)
    s = summarise(ss.y, args.samples)
    ly = lyapunov_exponent(
        model, args.omega, ss.y_final, n_periods=args.lyapunov_periods, rtol=args.rtol, atol=args.rtol
    )
    progress(2, 2)
    ok = bool(ss.ok) and bool(ly.ok)
    period = period_label(s.period)
    summary = {
        "omega": float(args.omega),
        "period": period,
        "impact": IMPACT_NAMES[int(s.impact)],
        "mean": float(s.mean),
        "rms": float(s.rms),
        "xmax": float(s.qmax),
        "xmin": float(s.qmin),
        "lyapunov": float(ly.exponent),
        "ok": ok,
        "n_transient": args.transient,
        "n_record": args.record,
        "samples_per_period": args.samples,
        "rtol": args.rtol,
    }
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    freq, amp = spectrum(ss.y[:, 0], args.samples, args.omega)
    nu = period if isinstance(period, int) else 2
    for name, draw in (
        ("phase_plane", lambda ax: plot_phase_plane(ss, ax=ax)),
        ("poincare", lambda ax: plot_poincare(ss, ax=ax)),
        ("spectrum", lambda ax: plot_spectrum(freq, amp, args.omega, nu=nu, ax=ax)),
    ):
        fig, ax = plt.subplots(figsize=(5, 4))
        draw(ax)
        fig.tight_layout()
        fig.savefig(out / f"{name}.png", dpi=120)
        plt.close(fig)
    print(
        f"simulate Ω={args.omega}: period {period}, impact {summary['impact']}, λ₁ = {summary['lyapunov']:.4g} -> {out}"
    )
    return 0 if ok else 1


def _common(p) -> None:
    p.add_argument("config", help="preset name (e.g. ch3-baseline) or TOML config path")
    p.add_argument("--out", required=True, help="output directory")
    p.add_argument("--transient", type=int, default=300, help="discarded excitation periods per Ω (default 300)")
    p.add_argument("--record", type=int, default=48, help="recorded excitation periods per Ω (default 48)")
    p.add_argument("--samples", type=int, default=64, help="samples per excitation period (default 64)")
    p.add_argument("--rtol", type=float, default=1e-9, help="integrator rtol = atol (default 1e-9)")


def add_parser(sub) -> None:
    p = sub.add_parser("sweep", help="sequential frequency sweep by time integration (CSV + plot)")
    _common(p)
    p.add_argument("--direction", choices=("up", "down"), default="up")
    p.add_argument("--omega-min", type=float, default=None)
    p.add_argument("--omega-max", type=float, default=None)
    p.add_argument("--step", type=float, default=0.01)
    p.add_argument("--chunk", type=int, default=10, help="points per compiled call (progress granularity)")
    p.set_defaults(func=_sweep)

    p = sub.add_parser("simulate", help="steady state at one Ω: class, Lyapunov exponent, figures")
    _common(p)
    p.add_argument("--omega", type=float, required=True, help="dimensionless mesh frequency Ω")
    p.add_argument("--lyapunov-periods", type=int, default=200, help="periods averaged for λ₁ (default 200)")
    p.set_defaults(func=_simulate)
