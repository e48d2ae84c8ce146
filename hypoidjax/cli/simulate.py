"""``hypoidjax simulate PRESET_OR_CONFIG --omega W --out DIR``: the steady state at one Ω.

Writes ``DIR/summary.json`` (``period``, ``impact``, ``mean``, ``rms``, ``lyapunov``, ...) and
``phase_plane.png``, ``poincare.png``, ``spectrum.png``. Integrates the dimensionless model
(x̃, t̃, Ω) with [`hypoidjax.steady_state`][].
"""

from ..io import prepare_output_dir, write_json
from ._common import (
    Progress,
    add_cache_argument,
    add_config_argument,
    add_out_argument,
    add_quiet_argument,
    cache_record,
    require_torsional,
)
from ._integration import add_integration_arguments, integration_options, integration_settings


def _cmd(args) -> int:
    from .. import IMPACT_NAMES, lyapunov_exponent, period_label, spectrum, steady_state, summarise
    from ..io.config import resolve_config
    from ..plotting.analysis import simulate_figures

    config = resolve_config(args.config)
    require_torsional(config, "simulate")
    model = config.system
    if not args.omega > 0:
        raise ValueError(f"--omega got {args.omega!r}; expected a number > 0 (dimensionless mesh frequency Ω)")
    if args.lyapunov_periods < 1:
        raise ValueError(f"--lyapunov-periods got {args.lyapunov_periods!r}; expected an integer >= 1")
    kw = integration_settings(args, config)
    options = integration_options(kw)
    out = prepare_output_dir(args.out)
    progress = Progress("simulate", quiet=args.quiet, interval=0.0)
    ss = steady_state(model, args.omega, options=options)
    progress(1, 2)
    spp = kw["samples_per_period"]
    s = summarise(ss.y, spp)
    ly = lyapunov_exponent(model, args.omega, ss.y_final, options, n_periods=args.lyapunov_periods)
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
        "integration": kw,
        "lyapunov_periods": args.lyapunov_periods,
        "config": config.record(),
        "compilation_cache": cache_record(args.cache),
    }
    write_json(out / "summary.json", summary)
    freq, amp = spectrum(ss.y[:, 0], spp, args.omega)
    simulate_figures(ss, freq, amp, args.omega, period, out)
    print(
        f"simulate Ω={args.omega}: period {period}, impact {summary['impact']}, λ₁ = {summary['lyapunov']:.4g} -> {out}"
    )
    return 0 if ok else 1


def add_parser(sub) -> None:
    p = sub.add_parser("simulate", help="steady state at one Ω: class, Lyapunov exponent, figures")
    add_config_argument(p)
    add_out_argument(p)
    p.add_argument("--omega", type=float, required=True, help="dimensionless mesh frequency Ω (required, > 0)")
    p.add_argument("--lyapunov-periods", type=int, default=200, help="excitation periods averaged for λ₁ (default 200)")
    add_integration_arguments(p)
    add_cache_argument(p)
    add_quiet_argument(p)
    p.set_defaults(func=_cmd)
