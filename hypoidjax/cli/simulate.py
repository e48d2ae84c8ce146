"""``hypoidjax simulate PRESET_OR_CONFIG (--omega W | --frequency HZ) --out DIR``: the steady state at one frequency.

- The dimensionless torsional pair: ``DIR/summary.json`` (``period``, ``impact``, ``mean``,
  ``rms``, ``lyapunov``, ...) and ``phase_plane.png``, ``poincare.png``, ``spectrum.png`` of
  x̃ (t̃, Ω), from [`hypoidjax.steady_state`][].
- A system with physical observables (the geared rotor, with time-varying bearings exact):
  ``DIR/run.json`` (inputs, the dynamic mesh force, its harmonics, every observable's
  statistics, period, impact class, λ₁, with ``units``), ``timeseries.csv`` (time [s], every
  DOF in m or rad, mesh force [N], mesh deflection and DTE [m]), ``spectrum.csv`` (the
  dynamic mesh force's amplitude spectrum, Hz and N), ``time_series.png``,
  ``phase_plane.png`` and ``poincare.png`` (mesh deflection δ − e0 in µm and its rate in
  mm/s), ``spectrum.png``.
"""

import numpy as np

from ..io import prepare_output_dir, write_csv, write_json
from ._common import (
    Progress,
    add_cache_argument,
    add_config_argument,
    add_out_argument,
    add_quiet_argument,
    cache_record,
    check_typed_values,
    frequency_from_hz,
    half_backlash,
    has_mesh_observables,
)
from ._integration import (
    add_integration_arguments,
    integration_options,
    integration_settings,
    observable_signals,
    observed_steady_state,
)


def _cmd(args) -> int:
    from .. import IMPACT_NAMES, lyapunov_exponent, period_label, spectrum, steady_state, summarise
    from ..io.config import resolve_config
    from ..plotting.analysis import simulate_figures

    check_typed_values(
        {},
        frequency=(args.frequency, "a mesh frequency > 0 Hz"),
        omega=(args.omega, "a number > 0 (dimensionless mesh frequency Ω)"),
        lyapunov_periods=(args.lyapunov_periods, "an integer >= 1"),
    )
    config = resolve_config(args.config)
    model = config.system
    if args.frequency is not None:
        args.omega = frequency_from_hz(model, args.frequency, "--frequency")
    kw = integration_settings(args, config)
    options = integration_options(kw)
    out = prepare_output_dir(args.out)
    if has_mesh_observables(config):
        return _observable_run(args, config, kw, options, out)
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


def _dof_unit(name: str) -> str:
    return "rad" if name.startswith("theta") else "m"


def _observable_run(args, config, kw, options, out) -> int:
    """`simulate` on a system with observables (SI outputs; see the module docstring)."""
    import hypoidjax as hj

    from .. import IMPACT_NAMES, lyapunov_exponent, period_label, spectrum
    from ..io.tables import observable_unit
    from ..plotting.rotor import observable_simulate_figures

    system, omega = config.system, float(args.omega)
    progress = Progress("simulate", quiet=args.quiet, interval=0.0)
    ss, stats, period, impact, poincare = observed_steady_state(system, omega, None, options)
    progress(1, 2)
    ly = lyapunov_exponent(system, omega, ss.y_final, options, n_periods=args.lyapunov_periods)
    progress(2, 2)
    obs, rate = observable_signals(system, ss)
    obs = {k: np.asarray(v) for k, v in obs.items()}
    spp = kw["samples_per_period"]
    mesh_hz = float(system.omega_to_hz(omega))
    freq, amp = (np.asarray(a) for a in spectrum(obs["mesh_force"], spp, mesh_hz))
    t_s = np.asarray(system.seconds(ss.t))
    q = np.asarray(system.physical_coordinates(ss.y[:, : system.ndof]))
    dof_cols = [f"{name}_{_dof_unit(name)}" for name in system.dof_names]
    signal_cols = {
        k: f"{k}_{observable_unit(system, k).replace(' ', '')}"
        for k in ("mesh_force", "mesh_deflection", "dte")
        if k in obs
    }
    rows = [
        {
            "t_s": float(t_s[i]),
            **dict(zip(dof_cols, map(float, q[i]))),
            **{c: float(obs[k][i]) for k, c in signal_cols.items()},
        }
        for i in range(t_s.size)
    ]
    write_csv(out / "timeseries.csv", rows, ["t_s", *dof_cols, *signal_cols.values()])
    write_csv(
        out / "spectrum.csv",
        [{"frequency_hz": float(f), "dynamic_mesh_force_amplitude_N": float(a)} for f, a in zip(freq, amp)],
        ["frequency_hz", "dynamic_mesh_force_amplitude_N"],
    )
    ok = bool(ss.ok) and bool(ly.ok)
    label = period_label(period)
    mf = stats["mesh_force"]
    units = {
        "mesh_frequency_hz": "Hz",
        "omega": "1 (the solvers' Ω)",
        "dynamic_mesh_force_N": "N (RMS of the mesh force minus its mean)",
        "dynamic_mesh_force_max_N": "N (max |F_m - mean|)",
        "mesh_force_harmonics": "N (amplitude of harmonic k of the mesh frequency)",
        "lyapunov_per_s": "1/s",
        "observables": {k: observable_unit(system, k) for k in stats},
        "timeseries.csv": {"t_s": "s", **{c: _dof_unit(n) for c, n in zip(dof_cols, system.dof_names)}},
        "spectrum.csv": {"frequency_hz": "Hz", "dynamic_mesh_force_amplitude_N": "N"},
    }
    stat_keys = ("mean", "rms", "peak", "max", "min")
    record = {
        "version": hj.__version__,
        **config.record(),
        "mesh_frequency_hz": mesh_hz,
        "omega": omega,
        "period": label,
        "impact": IMPACT_NAMES[int(impact)],
        "dynamic_mesh_force_N": float(mf["rms"]),
        "dynamic_mesh_force_max_N": float(mf["peak"]),
        "mesh_force_harmonics": [
            {"harmonic": k + 1, "frequency_hz": (k + 1) * mesh_hz, "amplitude_N": float(a)}
            for k, a in enumerate(np.asarray(mf["amplitudes"]))
        ],
        "observables": {k: {st: float(v[st]) for st in stat_keys} for k, v in sorted(stats.items())},
        "lyapunov_per_s": float(ly.exponent) / float(system.seconds(1.0)),
        "ok": ok,
        "integration": kw,
        "lyapunov_periods": args.lyapunov_periods,
        "units": units,
        "compilation_cache": cache_record(args.cache),
    }
    write_json(out / "run.json", record)
    b = half_backlash(system)
    figures = {
        "t_s": t_s,
        "mesh_force": obs["mesh_force"],
        "deflection": obs["mesh_deflection"],
        "rate": np.asarray(rate),
        "poincare": np.asarray(poincare),
        "freq_hz": freq,
        "amp_n": amp,
        "mesh_hz": mesh_hz,
        "half_backlash": None if b is None else float(b),
    }
    observable_simulate_figures(figures, out, title=f"{config.source}: {mesh_hz:.4g} Hz")
    print(
        f"simulate {mesh_hz:.6g} Hz: period {label}, impact {record['impact']}, dynamic mesh force "
        f"{record['dynamic_mesh_force_N']:.4g} N RMS -> {out}"
    )
    return 0 if ok else 1


def add_parser(sub) -> None:
    p = sub.add_parser(
        "simulate",
        help="steady state at one frequency: class, Lyapunov exponent, figures",
        description="The steady state at one mesh frequency by time integration: the dimensionless "
        "Ω (--omega) or, for models with physical scales, the mesh frequency in Hz (--frequency). "
        "Geared rotors (time-varying bearings exact) report the time series, the dynamic mesh "
        "force and its spectrum in Hz and N, and run.json with units.",
    )
    add_config_argument(p)
    add_out_argument(p)
    f = p.add_mutually_exclusive_group(required=True)
    f.add_argument(
        "--omega", type=float, default=None, help="dimensionless mesh frequency Ω (> 0; this or --frequency required)"
    )
    f.add_argument(
        "--frequency",
        type=float,
        default=None,
        metavar="HZ",
        help="mesh frequency [Hz] (> 0; models with physical scales: geared rotors, [physical] or [scales] configs)",
    )
    p.add_argument("--lyapunov-periods", type=int, default=200, help="excitation periods averaged for λ₁ (default 200)")
    add_integration_arguments(p)
    add_cache_argument(p)
    add_quiet_argument(p)
    p.set_defaults(func=_cmd)
