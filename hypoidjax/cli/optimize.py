"""``hypoidjax optimize CONFIG --out DIR``: gradient-based design against the peak response over a band.

Minimises the largest response measure over the period-1 branch in a frequency band plus
optional linear cost penalties, over bounded scalar parameters
([`hypoidjax.optimise_design`][] with [`hypoidjax.band_peak_objective`][]). The design comes
from the config's ``[design]`` table, each key overridable on the command line::

    [design]
    parameters = ["zeta", "rk"]        # scalar leaves of the model
    lower = [0.01, 0.5]
    upper = [0.1, 2.0]
    band = [0.65, 1.0]                 # Ω range of the peak
    penalty = [10.0, 0.0]              # cost per unit of each parameter (optional)
    measure = "rms"
    harmonics = 8
    steps = 20
    # learning_rate = 0.2             # optional: adam in the unconstrained coordinates instead

Writes ``DIR/history.csv`` (one row per iteration), ``DIR/design.png`` (convergence and the
before/after responses), ``DIR/optimum.json`` (the optimum, initial and final objective).
"""

import pathlib
import sys
import time

import numpy as np

from ..io import atomic_write, prepare_output_dir, write_csv, write_json
from ._common import add_out_argument, add_quiet_argument


DEFAULTS = {
    "parameters": None,
    "lower": None,
    "upper": None,
    "band": None,
    "branch_range": None,
    "penalty": None,
    "measure": "rms",
    "harmonics": 8,
    "steps": 20,
    "learning_rate": None,
}


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "optimize",
        help="gradient-based design of bounded parameters against the peak response over a band",
        description=__doc__.split("\n\n")[0],
    )
    p.add_argument(
        "config",
        metavar="CONFIG",
        help="TOML config with a [design] table, or a preset name (then give --parameters, --lower, --upper, --band)",
    )
    add_out_argument(p)
    p.add_argument("--parameters", nargs="+", default=None, help="scalar model leaves to design (design.parameters)")
    p.add_argument("--lower", type=float, nargs="+", default=None, help="lower bounds (design.lower)")
    p.add_argument("--upper", type=float, nargs="+", default=None, help="upper bounds (design.upper)")
    p.add_argument(
        "--band",
        type=float,
        nargs=2,
        default=None,
        metavar=("OMEGA_MIN", "OMEGA_MAX"),
        help="dimensionless frequency band of the peak (design.band)",
    )
    p.add_argument(
        "--penalty",
        type=float,
        nargs="+",
        default=None,
        help="linear cost per unit of each parameter (design.penalty; default 0)",
    )
    p.add_argument("--steps", type=int, default=None, help="optimiser iterations (design.steps; default 20)")
    p.add_argument(
        "--learning-rate",
        dest="learning_rate",
        type=float,
        default=None,
        help="use adam with this step in the unconstrained coordinates (design.learning_rate); "
        "default: projected gradient descent with a backtracking line search in the scaled box",
    )
    p.add_argument("--harmonics", type=int, default=None, help="harmonics R (design.harmonics; default 8)")
    add_quiet_argument(p)
    p.set_defaults(func=run)


def _load(spec: str):
    """The model and the ``[design]`` table of `spec` (a TOML path or a preset name)."""
    from ..io.config import read_toml, resolve, resolve_config

    path = pathlib.Path(spec)
    if path.suffix == ".toml" or path.is_file():
        cfg = read_toml(path)
        design = cfg.pop("design", {})
        if not isinstance(design, dict):
            raise ValueError(f"config key 'design' in '{path}' must be a table")
        return resolve(cfg, str(path)).system, design
    return resolve_config(spec).system, {}


def leaf_where(system, name: str):
    """``system -> leaf`` for a dotted attribute path (``zeta``, ``scales.backlash``); scalar leaves only."""
    parts = name.split(".")

    def where(s):
        for part in parts:
            s = getattr(s, part)
        return s

    try:
        leaf = where(system)
    except AttributeError:
        raise ValueError(f"design parameter {name!r}: the model has no such field") from None
    if np.ndim(leaf) != 0:
        raise ValueError(f"design parameter {name!r} has shape {np.shape(leaf)}; expected a scalar field")
    return where


def settings(args, design: dict) -> dict:
    """The design settings: command line over ``[design]`` over the defaults, checked."""
    unknown = set(design) - set(DEFAULTS)
    if unknown:
        raise ValueError(f"config key 'design.{sorted(unknown)[0]}' is unknown; expected one of {', '.join(DEFAULTS)}")
    s = {**DEFAULTS, **design}
    for k in DEFAULTS:
        v = getattr(args, k, None)
        if v is not None:
            s[k] = v
    for k in ("parameters", "lower", "upper", "band"):
        if s[k] is None:
            raise ValueError(f"--{k.replace('_', '-')} / config key 'design.{k}' is required")
    n = len(s["parameters"])
    for k in ("lower", "upper") + (("penalty",) if s["penalty"] is not None else ()):
        if len(s[k]) != n:
            raise ValueError(
                f"--{k} / config key 'design.{k}' has {len(s[k])} values; expected {n} (one per parameter)"
            )
    if not (len(s["band"]) == 2 and 0 < s["band"][0] < s["band"][1]):
        raise ValueError(
            f"--band / config key 'design.band' got {s['band']}; expected [omega_min, omega_max], 0 < min < max"
        )
    if s["steps"] < 1:
        raise ValueError(f"--steps / config key 'design.steps' got {s['steps']}; expected >= 1")
    if s["learning_rate"] is not None and not float(s["learning_rate"]) > 0:
        raise ValueError(
            f"--learning-rate / config key 'design.learning_rate' got {s['learning_rate']!r}; expected > 0"
        )
    return s


def design_figure(path, result, before, after, names):
    """Convergence history and the before/after response over the band."""
    from hypoidjax.plotting._figure import new_figure

    fig, axes = new_figure(1, 2, size=(5.5, 4))
    a1, a2 = axes[0]
    it = [h["iteration"] for h in result.history]
    obj = [h["objective"] for h in result.history]
    a1.plot(it, obj, "o-", label="objective (peak + penalty)")
    a1.plot(it, [h["response"] for h in result.history], "s--", label="peak response")
    bad = [h["iteration"] for h in result.history if not h["ok"]]
    if bad:
        a1.plot(bad, [np.nanmax(obj)] * len(bad), "rx", label="failed solve (not used)")
    a1.set_xlabel("iteration")
    a1.set_ylabel("objective")
    a1.set_title("convergence")
    a1.legend()
    for (w, y), lab, style in ((before, "initial design", "k-"), (after, "optimum", "r-")):
        a2.plot(w, y, style, label=lab)
    a2.set_xlabel("dimensionless mesh frequency Ω")
    a2.set_ylabel("response (RMS of x̃)")
    a2.set_title("before / after: " + ", ".join(f"{n}={v:.4g}" for n, v in zip(names, result.params)))
    a2.legend()
    fig.tight_layout()
    atomic_write(path, lambda f: fig.savefig(f, format="png", dpi=110), binary=True)


def response_curve(system, band, branch_range, harmonics):
    """``(Ω, RMS)`` of the period-1 branch over the band (NumPy)."""
    import hypoidjax as hj

    br = hj.continuation(system, *(branch_range or band), harmonics=harmonics, stability=False)
    n = int(br.n_points)
    return np.asarray(br.omega)[:n], np.asarray(br.rms)[:n]


def run(args) -> int:
    import jax.numpy as jnp
    import optax

    from .._workflows.design import band_peak_objective, optimise_design

    out = prepare_output_dir(args.out)
    system, design = _load(args.config)
    s = settings(args, design)
    wheres = [leaf_where(system, n) for n in s["parameters"]]
    where = lambda m: tuple(w(m) for w in wheres)
    weights = jnp.asarray(s["penalty"] if s["penalty"] is not None else [0.0] * len(wheres), float)
    rng = tuple(s["branch_range"]) if s["branch_range"] else None
    obj = band_peak_objective(*s["band"], measure=s["measure"], harmonics=s["harmonics"], branch_range=rng)
    t0 = time.perf_counter()
    res = optimise_design(
        obj,
        system,
        where,
        s["lower"],
        s["upper"],
        steps=s["steps"],
        penalty=lambda p: jnp.dot(weights, p),
        optimiser=None if s["learning_rate"] is None else optax.adam(s["learning_rate"]),
        names=s["parameters"],
    )
    seconds = time.perf_counter() - t0
    write_csv(out / "history.csv", res.history)
    before = response_curve(system, s["band"], rng, s["harmonics"])
    after = response_curve(res.system, s["band"], rng, s["harmonics"])
    design_figure(out / "design.png", res, before, after, s["parameters"])
    record = {
        "config": args.config,
        "design": s,
        "optimum": dict(zip(s["parameters"], map(float, res.params))),
        "objective": res.value,
        "initial_objective": res.initial_value,
        "evaluations": res.n_evaluations,
        "failed_evaluations": sum(not h["ok"] for h in res.history),
        "message": res.message,
        "seconds": seconds,
    }
    write_json(out / "optimum.json", record)
    if not args.quiet:
        print(
            f"optimize: {record['optimum']} objective {res.initial_value:.5g} -> {res.value:.5g} ({res.message})",
            file=sys.stderr,
        )
    return 0 if np.isfinite(res.value) else 1
