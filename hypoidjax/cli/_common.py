"""Options and output shared by the commands."""

import sys
import time

import jax


class Progress:
    """A progress line on stderr: redrawn in place on a terminal, otherwise one line at most
    every `interval` seconds (and at the end); silent with ``quiet=True``."""

    def __init__(self, label: str, *, quiet: bool = False, interval: float = 5.0, stream=None):
        self.label = label
        self.quiet = quiet
        self.interval = interval
        self.stream = stream if stream is not None else sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.start = time.monotonic()
        self.last = -float("inf")

    def __call__(self, done: int, total: int) -> None:
        if self.quiet:
            return
        now = time.monotonic()
        final = done >= total
        if not self.tty and not final and now - self.last < self.interval:
            return
        self.last = now
        elapsed = now - self.start
        eta = elapsed / done * (total - done) if 0 < done < total else 0.0
        text = f"{self.label}: {done}/{total} ({100 * done / max(total, 1):.0f}%), {elapsed:.0f} s"
        if 0 < done < total:
            text += f", about {eta:.0f} s left"
        if self.tty:
            self.stream.write("\r" + text + ("\n" if final else ""))
        else:
            self.stream.write(text + "\n")
        self.stream.flush()


def add_config_argument(p) -> None:
    p.add_argument(
        "config",
        metavar="PRESET_OR_CONFIG",
        help="preset name (list them with `hypoidjax presets`) or path to a TOML config (see docs/configs.md)",
    )


def add_out_argument(p) -> None:
    p.add_argument(
        "--out",
        required=True,
        metavar="DIR",
        help="output folder (required); created before computing, results written atomically",
    )


def add_quiet_argument(p) -> None:
    p.add_argument("--quiet", action="store_true", help="no progress line on stderr")


def add_cache_argument(p) -> None:
    p.add_argument(
        "--no-cache",
        action="store_true",
        help="do not use the persistent JAX compilation cache (~/.cache/hypoidjax/jax or $HYPOIDJAX_CACHE_DIR)",
    )


def add_table_arguments(p, table: str, flags: dict[str, str], title: str) -> None:
    """One option per ``[table]`` key of the config schema: ``flags`` maps ``--flag`` → key.

    The help shows the meaning, unit, default and the config key; the parsed default is
    ``None`` (not given), so a config value is used unless the option is typed.
    """
    from ..io.config import TABLES

    schema = TABLES[table]
    g = p.add_argument_group(title)
    for flag, key in flags.items():
        o = schema[key]
        default = "" if o.default is None else f"default {o.default}; "
        unit = f" [{o.unit}]" if o.unit and o.unit != "1" else ""
        kw = dict(type=o.type, default=None, metavar=key.upper() if o.type is not str else None)
        if o.choices:
            kw["choices"] = o.choices
            kw.pop("metavar")
        g.add_argument(flag, dest=key, help=f"{o.doc}{unit} ({default}config [{table}] {key})", **kw)
    p.set_defaults(**{f"_{table}_keys": tuple(flags.values())})


def table_values(args, table: str) -> dict:
    """The ``[table]`` keys of the options `add_table_arguments` made (``None`` where not typed)."""
    return {k: getattr(args, k) for k in getattr(args, f"_{table}_keys", ())}


def compilation_cache(args) -> dict:
    """Turn on the persistent JAX compilation cache unless ``--no-cache``; returns its status
    (what [`hypoidjax.enable_compilation_cache`][] did) for the run record."""
    from .._cache import enable_compilation_cache

    return enable_compilation_cache(path=False if args.no_cache else None)


def cache_record(start: dict | None) -> dict | None:
    """The cache status at the start of a run with the hits and writes seen since."""
    if start is None:
        return None
    from .._cache import cache_status

    return {**start, "activity": cache_status()}


def frequency_range(system, s: dict, given: dict) -> None:
    """Set ``omega_min``/``omega_max`` from ``hz_min``/``hz_max`` where those are given (a bound
    typed on the command line wins over the config's bound in the other unit)."""
    from ..io.tables import hz_to_frequency

    for key, target in (("hz_min", "omega_min"), ("hz_max", "omega_max")):
        if s.get(key) is None or (given.get(target) is not None and given.get(key) is None):
            continue
        to_omega = hz_to_frequency(system)
        if to_omega is None:
            flag = "--" + key.replace("_", "-")
            raise ValueError(
                f"{flag} / config key 'solver.{key}' needs a model with physical scales ([physical], [scales] or "
                "a geared rotor); give --omega-min/--omega-max instead"
            )
        _check_positive_hz(key, s[key])
        s[target] = to_omega(s[key])


def _check_positive_hz(key: str, value) -> None:
    """A ``[solver]`` Hz bound `key` (``hz_min``/``hz_max``) must be > 0 (NaN refused)."""
    if not value > 0:
        raise ValueError(f"--{key.replace('_', '-')} / config key 'solver.{key}' got {value!r}; expected > 0 Hz")


def check_frequency_range(s: dict) -> None:
    """``0 < omega_min < omega_max``, or a message naming the options and config keys."""
    if not s["omega_max"] > s["omega_min"] > 0:
        raise ValueError(
            f"--omega-min / --omega-max (config [solver] omega_min, omega_max) got {s['omega_min']!r}, "
            f"{s['omega_max']!r}; expected 0 < omega_min < omega_max"
        )


def check_hz_range(s: dict) -> None:
    """``hz_min < hz_max`` where both are given, or a message naming the options and config keys."""
    lo, hi = s.get("hz_min"), s.get("hz_max")
    if lo is not None and hi is not None and not hi > lo:
        raise ValueError(
            f"--hz-min / --hz-max (config [solver] hz_min, hz_max) got {lo!r}, {hi!r}; expected hz_min < hz_max"
        )


def check_typed_values(given: dict, **positive) -> None:
    """Refuse values typed on the command line that no model accepts, before the model is built
    (a geared rotor's build takes seconds): the ``[solver]`` bounds in `given` (a Hz bound
    ≤ 0, a Hz or Ω range the wrong way round) and every ``flag=(value, expected)`` whose value
    is typed and not > 0 (NaN included). The checks after the build stay: they also see the
    config's values."""
    check_hz_range(given)
    for key in ("hz_min", "hz_max"):
        if given.get(key) is not None:
            _check_positive_hz(key, given[key])
    if given.get("omega_min") is not None and given.get("omega_max") is not None:
        check_frequency_range(given)
    for name, (value, expected) in positive.items():
        if value is not None and not value > 0:
            raise ValueError(f"--{name.replace('_', '-')} got {value!r}; expected {expected}")


def has_mesh_observables(config) -> bool:
    """Whether the config's system reports physical observables with the mesh force and
    deflection (the geared rotor, the drivelines): ``sweep`` and ``simulate`` then report SI
    outputs in Hz and N."""
    system = config.system
    fn = getattr(system, "observables", None)
    if fn is None:
        return False
    q = jax.ShapeDtypeStruct((system.ndof,), float)
    return {"mesh_force", "mesh_deflection"} <= set(jax.eval_shape(fn, 0.0, q, q, 1.0))


def frequency_from_hz(system, hz: float, flag: str) -> float:
    """The solvers' Ω of mesh frequency `hz` [Hz] typed as `flag`, or a message naming it."""
    from ..io.tables import hz_to_frequency

    to_omega = hz_to_frequency(system)
    if to_omega is None:
        raise ValueError(
            f"{flag} needs a model with physical scales ([physical], [scales] or a geared rotor); "
            "give the dimensionless Ω instead"
        )
    if not hz > 0:
        raise ValueError(f"{flag} got {hz!r}; expected a mesh frequency > 0 Hz")
    return to_omega(hz)


def half_backlash(system):
    """Half backlash b [m] of the system's ``mesh`` component (the flanks touch where the mesh
    deflection relative to the unloaded TE, observable ``mesh_deflection``, has ``|δ - e0| > b``);
    ``None`` when it has none."""
    try:
        return system.component("mesh").mesh.backlash
    except (AttributeError, ValueError, KeyError):
        return None
