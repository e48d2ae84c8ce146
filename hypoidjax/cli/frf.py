"""``hypoidjax frf PRESET_OR_CONFIG --out DIR``: the period-ν frequency response by HBM + continuation.

Writes ``DIR/branch.csv`` (one row per continuation point), ``DIR/frf.png`` and
``DIR/run.json`` (inputs, resolved model, timings, result, turning points and bifurcations).
"""

import time

import numpy as np

from ..io import prepare_output_dir, write_csv, write_json
from ._common import add_config_argument, add_out_argument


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


def branch_rows(branch) -> tuple[list[dict], list[str]]:
    """The ``branch.csv`` rows and columns: summaries, then the coefficients of coordinate 0."""
    d = branch.to_numpy()
    mu = np.abs(d["multipliers"])
    ncoef = d["coeffs"].shape[1]
    columns = BRANCH_COLUMNS + [f"x{j}" for j in range(ncoef)]
    rows = []
    for i in range(len(d["omega"])):
        row = dict(
            omega=float(d["omega"][i]),
            mean=float(d["mean"][i]),
            rms=float(d["rms"][i]),
            stable=bool(d["stable"][i]),
            xmax=float(d["xmax"][i]),
            xmin=float(d["xmin"][i]),
            max_abs_multiplier=float(mu[i, 0]),
            bifurcation=d["label"][i],
            newton_iterations=int(d["iterations"][i]),
            converged=bool(d["converged"][i]),
        )
        row.update({f"x{j}": float(v) for j, v in enumerate(d["coeffs"][i, :, 0])})
        rows.append(row)
    return rows, columns


def run_frf(
    spec: str, out, *, harmonics=None, samples=None, subharmonic=None, omega_min=None, omega_max=None, max_points=None
) -> dict:
    """Compute and write the branch; returns the run record (also written as run.json)."""
    import hypoidjax as hj
    from hypoidjax.io.config import load_config
    from hypoidjax.plotting.frf import frf_figure

    model, opts = load_config(spec)
    pick = lambda v, key, default: v if v is not None else opts.get(key, default)
    r = pick(harmonics, "harmonics", 16)
    nu = pick(subharmonic, "subharmonic", 1)
    n = pick(samples, "samples", None)
    lo = pick(omega_min, "omega_min", 0.2)
    hi = pick(omega_max, "omega_max", 2.5)
    mp = pick(max_points, "max_points", 2000)
    kw = dict(harmonics=r, samples=n, subharmonic=nu, max_points=mp)
    hj.HarmonicBalance(r, n, nu)  # validate before compiling
    out = prepare_output_dir(out)
    # Run twice: the first call compiles and solves, the second only solves, so run.json can
    # report compile and solve time separately (the second run costs < 1 s warm).
    t0 = time.perf_counter()
    branch = hj.continuation(model, lo, hi, **kw)
    branch.omega.block_until_ready()
    t1 = time.perf_counter()
    branch = hj.continuation(model, lo, hi, **kw)
    branch.omega.block_until_ready()
    t2 = time.perf_counter()
    rows, columns = branch_rows(branch)
    write_csv(out / "branch.csv", rows, columns)
    frf_figure(branch, out / "frf.png", title=f"{spec}: period-{nu}, R = {r}")
    d = branch.to_numpy()
    i = int(np.argmax(d["rms"])) if len(d["rms"]) else 0
    record = {
        "version": hj.__version__,
        "config": spec,
        "model": model.to_dict(),
        "harmonics": r,
        "samples": branch.hb.n_samples,
        "subharmonic": nu,
        "omega_min": lo,
        "omega_max": hi,
        "points": len(branch),
        "compile_seconds": (t1 - t0) - (t2 - t1),
        "solve_seconds": t2 - t1,
        "result": branch.result_message(),
        "turning_points": branch.turning_points(),
        "bifurcations": [{"index": k, "label": lab, "omega": w} for k, lab, w in branch.bifurcations()],
        "peak": {"omega": float(d["omega"][i]), "rms": float(d["rms"][i])} if len(d["rms"]) else None,
    }
    if model.scales is not None and record["peak"]:
        record["peak"]["frequency_hz"] = float(model.scales.omega_to_hz(record["peak"]["omega"]))
        record["peak"]["rms_um"] = float(model.scales.x_to_um(record["peak"]["rms"]))
    write_json(out / "run.json", record)
    return record


def _cmd(args) -> int:
    rec = run_frf(
        args.config,
        args.out,
        harmonics=args.harmonics,
        samples=args.samples,
        subharmonic=args.subharmonic,
        omega_min=args.omega_min,
        omega_max=args.omega_max,
    )
    print(
        f"frf {args.config}: {rec['points']} points, result {rec['result']}, "
        f"compile {rec['compile_seconds']:.2f} s, solve {rec['solve_seconds']:.3f} s; wrote {args.out}"
    )
    return 0 if rec["result"] == "successful" else 1


def add_parser(sub) -> None:
    p = sub.add_parser("frf", help="frequency response by harmonic balance and arc-length continuation")
    add_config_argument(p)
    add_out_argument(p)
    p.add_argument("--harmonics", type=int, default=None, help="R, number of harmonics (default 16)")
    p.add_argument("--samples", type=int, default=None, help="AFT samples per period (default 16R, power of 2)")
    p.add_argument("--subharmonic", type=int, default=None, help="ν for period-ν solutions (default 1)")
    p.add_argument("--omega-min", type=float, default=None, help="low end of the Ω range (default 0.2)")
    p.add_argument("--omega-max", type=float, default=None, help="high end of the Ω range (default 2.5)")
    p.set_defaults(func=_cmd)
