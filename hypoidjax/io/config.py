"""Configs: a preset name or a TOML file, validated with key paths and resolved in full.

The schema (every key, type, unit and default) is documented in ``docs/configs.md`` and
printed, resolved, by ``hypoidjax frf CONFIG --dump-config``. In short::

    preset = "ch3-baseline"        # optional base case (`hypoidjax presets`); [model] overrides it

    [model]                        # dimensionless fields of TorsionalGearPair (eq 3.31a)
    Tp = 0.3                       # Tg not given: T̃g = η T̃p (the derived-value rule)
    te = [0.0, 0.0, -0.5]          # series: [mean, cos 1, sin 1, ...]

    [physical]                     # or: SI inputs of TorsionalGearPair.from_physical
    Ip = 0.03                      # kg m² (mutually exclusive with preset and [model])

    [solver]                       # harmonic balance and continuation (frf)
    harmonics = 16

    [integration]                  # time integration (sweep, simulate)
    rtol = 1e-9

A geared-rotor config sets ``[model] kind = "geared-rotor"`` and is built by the rotor side's
``rotor_from_config``. Unknown keys and bad values are refused with ``ValueError`` naming the
key path, the value and what was expected.
"""

import dataclasses
import math
import pathlib
import sys
from typing import Any

import jax.numpy as jnp

from .._systems.torsional import DimensionalScales, TorsionalGearPair
from ..presets import PRESETS, preset


if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

MODEL_KINDS = ("torsional", "geared-rotor")

#: Dimensionless scalar fields of [`hypoidjax.TorsionalGearPair`][] (key: meaning).
SCALAR_FIELDS = {
    "Tp": "pinion torque T̃p (eq 3.31d)",
    "Tg": "gear torque T̃g (eq 3.31d); derived as η T̃p when not given",
    "zeta": "damping ratio ζ (eq 3.31b), >= 0",
    "eta": "inertia/radius ratio η (eq 3.31c), > 0",
    "rk": "coast/drive ratio of the mean mesh stiffness, > 0",
    "rda": "coast/drive ratio of the mean mesh damping, > 0",
    "rp": "coast/drive ratio of the mean pinion rotation radius, > 0",
    "rg": "coast/drive ratio of the mean gear rotation radius, > 0",
    "side_switch": "x̃ at which k, c, λp, λg switch drive/coast (text: -1)",
    "g_switch": "x̃ at which g switches drive/coast (text: 0, eq 3.18b)",
    "switch_width": "0: sharp switch; w > 0: tanh blend over w",
}
#: Dimensionless Fourier series of the mesh phase, ``[mean, cos 1, sin 1, cos 2, ...]``.
SERIES_FIELDS = {
    "k_d": "drive mesh stiffness / its mean",
    "k_c": "coast mesh stiffness / its mean",
    "c_d": "drive mesh damping / its mean",
    "c_c": "coast mesh damping / its mean",
    "lam_pd": "drive pinion rotation radius / its mean",
    "lam_pc": "coast pinion rotation radius / its mean",
    "lam_gd": "drive gear rotation radius / its mean",
    "lam_gc": "coast gear rotation radius / its mean",
    "te": "unloaded transmission error ẽ = e/b",
}
#: SI inputs of [`hypoidjax.TorsionalGearPair.from_physical`][] (key: (unit, meaning, required)).
PHYSICAL_FIELDS = {
    "Ip": ("kg m^2", "pinion torsional inertia", True),
    "Ig": ("kg m^2", "gear torsional inertia", True),
    "Tp": ("N m", "pinion torque", True),
    "Tg": ("N m", "gear torque; derived as (λgd1/λpd1) Tp when not given", False),
    "backlash": ("m", "half backlash b (total backlash 2b)", True),
    "lam_pd": ("m", "drive pinion rotation radius (series)", True),
    "lam_gd": ("m", "drive gear rotation radius (series)", True),
    "k_d": ("N/m", "drive mesh stiffness (series)", True),
    "c_d": ("N s/m", "drive mesh damping (series)", True),
    "lam_pc": ("m", "coast pinion rotation radius (series); default lam_pd", False),
    "lam_gc": ("m", "coast gear rotation radius (series); default lam_gd", False),
    "k_c": ("N/m", "coast mesh stiffness (series); default k_d", False),
    "c_c": ("N s/m", "coast mesh damping (series); default c_d", False),
    "te": ("m", "unloaded transmission error (series); default 0", False),
    "side_switch": ("1", "as [model] side_switch (dimensionless x̃)", False),
    "g_switch": ("1", "as [model] g_switch (dimensionless x̃)", False),
    "switch_width": ("1", "as [model] switch_width (dimensionless x̃)", False),
}
PHYSICAL_SERIES = ("lam_pd", "lam_gd", "lam_pc", "lam_gc", "k_d", "k_c", "c_d", "c_c", "te")
#: Scales for a dimensionless [model]: results also in Hz and µm.
SCALES_FIELDS = {"omega_n": ("rad/s", "linear natural frequency ωn"), "backlash": ("m", "half backlash b")}


@dataclasses.dataclass(frozen=True)
class Option:
    """One key of a ``[solver]`` or ``[integration]`` table: type, default, unit, meaning."""

    type: type
    default: Any
    unit: str
    doc: str
    choices: tuple = ()
    finite: bool = True


#: ``[solver]``: harmonic balance and continuation (``frf``); Ω is the dimensionless mesh frequency.
SOLVER_OPTIONS = {
    "harmonics": Option(int, 16, "1", "R, harmonics of the HBM solution"),
    "samples": Option(int, None, "1", "AFT samples per period (default: 16R rounded up to a power of 2, >= 64)"),
    "subharmonic": Option(int, 1, "1", "ν for period-ν solutions"),
    "formulation": Option(
        str,
        "auto",
        "",
        "full, condensed or auto (condensed when the system has a linear structure)",
        ("auto", "full", "condensed"),
    ),
    "omega_min": Option(float, 0.2, "dimensionless Ω", "low end of the frequency range"),
    "omega_max": Option(float, 2.5, "dimensionless Ω", "high end of the frequency range"),
    "hz_min": Option(float, None, "Hz", "low end in mesh frequency (models with physical scales; overrides omega_min)"),
    "hz_max": Option(
        float, None, "Hz", "high end in mesh frequency (models with physical scales; overrides omega_max)"
    ),
    "max_points": Option(int, 2000, "1", "branch buffer size"),
    "step": Option(float, 0.02, "arc length", "initial continuation step"),
    "min_step": Option(float, 1e-6, "arc length", "smallest continuation step before giving up"),
    "max_step": Option(float, 0.1, "arc length", "largest continuation step"),
    "newton_steps": Option(int, 12, "1", "Newton iterations per corrector"),
    "tol": Option(float, 1e-8, "1", "Newton tolerance on the residual"),
}
#: ``[integration]``: time integration (``sweep``, ``simulate``); fields of `IntegrationOptions`.
INTEGRATION_OPTIONS = {
    "solver": Option(
        str,
        "dopri8",
        "",
        "dopri8, tsit5, dopri5 (adaptive) or rk8-switch (fixed step, split at switches)",
        ("dopri8", "tsit5", "dopri5", "rk8-switch"),
    ),
    "rtol": Option(float, 1e-9, "1", "relative tolerance (adaptive solvers)"),
    "atol": Option(float, 1e-9, "1", "absolute tolerance (adaptive solvers)"),
    "max_steps": Option(int, 1_000_000, "1", "step budget of one run"),
    "samples_per_period": Option(int, 64, "1", "record samples per excitation period"),
    "n_transient": Option(int, 300, "periods", "discarded excitation periods per Ω"),
    "n_record": Option(int, 48, "periods", "recorded excitation periods per Ω"),
    "steps_per_period": Option(int, 128, "1", "rk8-switch only: steps per excitation period"),
    "max_step": Option(float, math.inf, "t̃", "rk8-switch only: largest step (inf: no bound)", finite=False),
    "n_locate": Option(int, 2, "1", "rk8-switch only: Newton iterations placing a step end on a switch"),
}
TABLES = {"solver": SOLVER_OPTIONS, "integration": INTEGRATION_OPTIONS}
TOP_KEYS = ("preset", "model", "physical", "scales", "solver", "integration", "design")
#: Tables read by one command only and validated there (``[design]``: ``hypoidjax optimize``).
COMMAND_TABLES = ("design",)


def _bad(path: str, value: Any, expected: str) -> ValueError:
    return ValueError(f"config key '{path}' = {value!r}: expected {expected}")


def _number(path: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise _bad(path, value, "a finite number")
    return float(value)


def _series(path: str, value: Any) -> list[float]:
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        value = [value]
    if not isinstance(value, list) or len(value) % 2 != 1:
        raise _bad(path, value, "a number or a list of odd length [mean, cos 1, sin 1, ...]")
    return [_number(f"{path}[{i}]", v) for i, v in enumerate(value)]


def _table(path: str, value: Any) -> dict:
    if not isinstance(value, dict):
        raise _bad(path, value, "a table")
    return value


def _refused_field(error: ValueError, table: dict) -> str:
    """The config key a model refusal is about (the model names its field as ``(name=...)``)."""
    for key in table:
        if any(f"({key}{c}" in str(error) for c in "= ["):
            return key
    return "?"


def _check_keys(path: str, table: dict, allowed) -> None:
    for key in table:
        if key not in allowed:
            raise _bad(f"{path}{key}", table[key], f"one of {sorted(allowed)}")


def _option(path: str, opt: Option, value: Any):
    if opt.type is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise _bad(path, value, "an integer")
        return value
    if opt.type is str:
        if not isinstance(value, str) or (opt.choices and value not in opt.choices):
            raise _bad(path, value, f"one of {list(opt.choices)}" if opt.choices else "a string")
        return value
    if not opt.finite and isinstance(value, float) and value == math.inf:
        return value
    return _number(path, value)


def _options(cfg: dict, name: str) -> dict:
    table = _table(name, cfg.get(name, {}))
    schema = TABLES[name]
    _check_keys(f"{name}.", table, schema)
    return {k: _option(f"{name}.{k}", schema[k], v) for k, v in table.items()}


@dataclasses.dataclass(frozen=True)
class Config:
    """A resolved config: the system, the options the file gave, and how values were derived.

    - `source`: the preset name or the config path.
    - `kind`: ``"torsional"`` or ``"geared-rotor"``.
    - `system`: the model (an [`hypoidjax.AbstractSystem`][]).
    - `solver`, `integration`: the ``[solver]`` / ``[integration]`` keys the config gave.
    - `derived`: ``{key path: rule and value}`` for every value computed from others.
    - `raw`: the parsed config (empty for a preset name).
    """

    source: str
    kind: str
    system: Any
    solver: dict
    integration: dict
    derived: dict
    raw: dict

    def settings(self, table: str, given: dict | None = None) -> dict:
        """Every key of ``[table]`` resolved: `given` (CLI options, ``None`` = not given) over the
        config over the defaults."""
        out = {k: o.default for k, o in TABLES[table].items()}
        out.update(getattr(self, table))
        out.update({k: v for k, v in (given or {}).items() if v is not None})
        return out

    def model_table(self) -> dict:
        """The model as a complete ``[model]`` table (dimensionless fields; torsional only)."""
        if self.kind != "torsional":
            table = dict(_table("model", self.raw.get("model", {})))
            if not self.raw:  # a preset name
                table["preset"] = self.source
            elif "preset" in self.raw:
                table["preset"] = self.raw["preset"]
            return {"kind": self.kind, **{k: v for k, v in table.items() if k != "kind"}}
        d = self.system.to_dict()
        d.pop("omega_n", None)
        d.pop("backlash", None)
        return {"kind": "torsional", **d}

    def record(self) -> dict:
        """What ``run.json`` echoes: source, kind, the resolved model and the derived-value rules."""
        out = {"source": self.source, "kind": self.kind, "model": self.model_table(), "derived": dict(self.derived)}
        scales = getattr(self.system, "scales", None)
        if scales is not None:
            out["scales"] = {"omega_n": float(scales.omega_n), "backlash": float(scales.backlash)}
        return out

    def to_toml(self, solver: dict | None = None, integration: dict | None = None) -> str:
        """The full resolved configuration as TOML that loads back to the same model."""
        lines = [f"# resolved configuration of {self.source}"]
        for key, rule in self.derived.items():
            lines.append(f"# derived: {key} = {rule}")
        if self.kind != "torsional":
            lines.append(dump_toml({"model": self.model_table()}))
        else:
            model_notes = {k: ("", v) for k, v in (SCALAR_FIELDS | SERIES_FIELDS).items()}
            lines.append(dump_toml({"model": self.model_table()}, units=model_notes))
            rec = self.record()
            if "scales" in rec:
                lines.append(dump_toml({"scales": rec["scales"]}, units=SCALES_FIELDS))
        tables = {"solver": self.settings("solver", solver), "integration": self.settings("integration", integration)}
        for name, values in tables.items():
            units = {k: (o.unit, o.doc) for k, o in TABLES[name].items()}
            lines.append(dump_toml({name: {k: v for k, v in values.items() if v is not None}}, units=units))
        return "\n".join(lines)


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return "inf" if v == math.inf else "-inf" if v == -math.inf else "nan" if v != v else repr(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {v!r} as TOML")


def dump_toml(doc: dict, units: dict | None = None) -> str:
    """A small TOML writer for configs: top-level keys, then one level of tables.

    `units` maps a key to ``(unit, meaning)``, written as a trailing comment.
    """
    units = units or {}
    head, tables = [], []
    for key, value in doc.items():
        if isinstance(value, dict):
            tables.append(f"\n[{key}]")
            for k, v in value.items():
                note = units.get(k)
                comment = ""
                if note:
                    comment = f"  # [{note[0]}] {note[1]}" if note[0] not in ("", "1") else f"  # {note[1]}"
                tables.append(f"{k} = {_toml_value(v)}{comment}")
        else:
            head.append(f"{key} = {_toml_value(value)}")
    return "\n".join(head + tables)


def _torsional(cfg: dict) -> tuple[TorsionalGearPair, dict]:
    derived: dict[str, str] = {}
    if "physical" in cfg:
        if "model" in cfg or "preset" in cfg:
            raise _bad("physical", "...", "[physical] alone, without preset or [model]")
        if "scales" in cfg:
            raise _bad("scales", cfg["scales"], "no [scales] with [physical] (the scales are derived from it)")
        phys = _table("physical", cfg["physical"])
        _check_keys("physical.", phys, PHYSICAL_FIELDS)
        kw: dict[str, Any] = {}
        for k, v in phys.items():
            kw[k] = jnp.asarray(_series(f"physical.{k}", v)) if k in PHYSICAL_SERIES else _number(f"physical.{k}", v)
        for req, (_, _, required) in PHYSICAL_FIELDS.items():
            if required and req not in kw:
                raise _bad(f"physical.{req}", None, "a value (required)")
        try:
            model = TorsionalGearPair.from_physical(**kw)
        except ValueError as e:
            raise ValueError(f"config key 'physical.{_refused_field(e, phys)}': {e}") from None
        if "Tg" not in phys:
            derived["physical.Tg"] = f"(λgd1/λpd1) Tp (Tg not given), so model.Tg = {float(model.Tg):.6g}"
        for k in ("lam_pc", "lam_gc", "k_c", "c_c"):
            if k not in phys:
                derived[f"physical.{k}"] = f"physical.{k[:-1]}d (coast side not given: same as drive)"
        derived["model"] = (
            "dimensionless fields from [physical] by eqs 3.19-3.31: ωn = sqrt(kd1/me1), "
            "me1 = 1/(λpd1²/Ip + λgd1²/Ig), ζ = cd1 λpd1²/(2 Ip ωn), η = Ip λgd1²/(Ig λpd1²), "
            f"T̃p = λpd1 Tp/(b ωn² Ip); ωn = {float(model.scales.omega_n):.6g} rad/s"
        )
        return model, derived
    name = cfg.get("preset", "ch3-baseline")
    if not isinstance(name, str) or name not in PRESETS:
        raise _bad("preset", name, f"one of {list(PRESETS)} (see `hypoidjax presets`)")
    if "preset" not in cfg:
        derived["preset"] = "ch3-baseline (no preset and no [physical] given)"
    model = preset(name)
    if not isinstance(model, TorsionalGearPair):
        raise _bad("preset", name, 'a torsional preset; for this one set [model] kind = "geared-rotor"')
    fields = {k: v for k, v in _table("model", cfg.get("model", {})).items() if k != "kind"}
    _check_keys("model.", fields, set(SCALAR_FIELDS) | set(SERIES_FIELDS))
    base = {f: getattr(model, f) for f in (*SCALAR_FIELDS, *SERIES_FIELDS)}
    base["scales"] = model.scales
    if "Tg" not in fields and ("Tp" in fields or "eta" in fields):
        base["Tg"] = None  # the derived-value rule: T̃g = η T̃p
    for k, v in fields.items():
        base[k] = _number(f"model.{k}", v) if k in SCALAR_FIELDS else jnp.asarray(_series(f"model.{k}", v))
    if "scales" in cfg:
        sc = _table("scales", cfg["scales"])
        _check_keys("scales.", sc, SCALES_FIELDS)
        for k in SCALES_FIELDS:
            if k not in sc:
                raise _bad(f"scales.{k}", None, "a value (required in [scales])")
            if not _number(f"scales.{k}", sc[k]) > 0:
                raise _bad(f"scales.{k}", sc[k], "a number > 0")
        base["scales"] = DimensionalScales(float(sc["omega_n"]), float(sc["backlash"]))
    try:
        model = TorsionalGearPair(**base)
    except ValueError as e:  # a value the model refuses: name it by its key path
        raise ValueError(f"config key 'model.{_refused_field(e, fields)}': {e}") from None
    if base["Tg"] is None:
        given = "Tp" if "Tp" in fields else "eta"
        derived["model.Tg"] = f"eta * Tp = {float(model.Tg):.6g} (Tg not given, {given} given)"
    elif "Tg" not in fields:
        derived.update(_preset_rule(name, model))
    return model, derived


def _preset_rule(name: str, model) -> dict:
    """The preset's own gear torque rule, when it follows T̃g = η T̃p."""
    tg, rule = float(model.Tg), float(model.eta) * float(model.Tp)
    if math.isclose(tg, rule, rel_tol=1e-9, abs_tol=1e-15):
        return {"model.Tg": f"eta * Tp = {tg:.6g} (from preset {name!r}, which gives no Tg)"}
    return {}


def _geared_rotor(cfg: dict):
    """The geared rotor of the ``[model]`` table (``kind = "geared-rotor"``, ``preset``, overrides)."""
    try:
        from .._systems.rotor_presets import rotor_from_config
    except ImportError:
        raise ValueError(
            "config key 'model.kind' = 'geared-rotor': geared-rotor configs are not available in this build"
        ) from None
    for key in cfg:
        if key not in ("preset", "model", *TABLES, *COMMAND_TABLES):
            raise _bad(key, cfg[key], "no such table for a geared-rotor config ([model], [solver], [integration])")
    table = dict(cfg["model"])
    if "preset" in cfg:
        if "preset" in table:
            raise _bad("preset", cfg["preset"], "the preset once: at the top or in [model], not both")
        table["preset"] = cfg["preset"]
    return rotor_from_config(table)


def resolve(cfg: dict, source: str = "<config>") -> Config:
    """Validate a parsed config dict and build its system (see the module docstring)."""
    _check_keys("", cfg, TOP_KEYS)
    model_table = _table("model", cfg.get("model", {}))
    kind = model_table.get("kind", "torsional")
    if kind not in MODEL_KINDS:
        raise _bad("model.kind", kind, f"one of {list(MODEL_KINDS)}")
    solver, integration = _options(cfg, "solver"), _options(cfg, "integration")
    if kind == "geared-rotor":
        system, derived = _geared_rotor(cfg), {}
    else:
        system, derived = _torsional(cfg)
    return Config(source, kind, system, solver, integration, derived, cfg)


def model_from_dict(cfg: dict):
    """Build the model from a parsed config dict (see the module docstring)."""
    return resolve(cfg).system


def solver_options(cfg: dict) -> dict:
    """The validated ``[solver]`` table (only the keys given)."""
    return _options(cfg, "solver")


def read_toml(path) -> dict:
    """Parse the TOML file `path`; errors name the path."""
    p = pathlib.Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as e:
        raise ValueError(f"cannot read config '{p}': {e.strerror or e}") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ValueError(f"config '{p}' is not valid TOML: {e}") from None


def resolve_config(spec: str) -> Config:
    """A preset name or a path to a TOML config → the resolved [`Config`][hypoidjax.io.config.Config]."""
    if spec in PRESETS:
        system = preset(spec)
        if not isinstance(system, TorsionalGearPair):
            return Config(spec, "geared-rotor", system, {}, {}, {}, {})
        return Config(spec, "torsional", system, {}, {}, _preset_rule(spec, system), {})
    path = pathlib.Path(spec)
    if path.suffix != ".toml" or not path.is_file():
        raise ValueError(
            f"{spec!r} is neither a preset nor an existing .toml config; presets (`hypoidjax presets`): "
            + ", ".join(PRESETS)
        )
    return resolve(read_toml(path), str(path))


def load_config(spec: str) -> tuple[Any, dict]:
    """A preset name or a path to a TOML config → ``(model, the [solver] keys given)``."""
    c = resolve_config(spec)
    return c.system, dict(c.solver)
