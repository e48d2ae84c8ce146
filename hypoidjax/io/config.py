"""Configs: a preset name or a TOML file with the presets' fields, validated with key paths.

A config file looks like::

    preset = "ch3-baseline"        # optional base case; fields below override it

    [model]                        # dimensionless fields of TorsionalGearPair (eq 3.31a)
    Tp = 0.3
    te = [0.0, 0.0, -0.5]          # series: [mean, cos 1, sin 1, ...]

    [physical]                     # or: physical inputs of TorsionalGearPair.from_physical
    Ip = 0.03                      # (mutually exclusive with [model] and preset)

    [solver]                       # optional defaults for the CLI
    harmonics = 16
    omega_min = 0.2

Unknown keys and bad values are refused with ``ValueError`` naming the key path, the value and
what was expected.
"""

import math
import pathlib
import sys
from typing import Any

import jax.numpy as jnp

from .._systems.torsional import TorsionalGearPair
from ..presets import PRESETS, preset


if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib


SCALAR_FIELDS = ("Tp", "Tg", "zeta", "eta", "rk", "rda", "rp", "rg", "side_switch", "g_switch", "switch_width")
SERIES_FIELDS = ("k_d", "k_c", "c_d", "c_c", "lam_pd", "lam_pc", "lam_gd", "lam_gc", "te")
PHYSICAL_SCALARS = ("Ip", "Ig", "Tp", "Tg", "backlash", "side_switch", "g_switch", "switch_width")
PHYSICAL_SERIES = ("lam_pd", "lam_gd", "lam_pc", "lam_gc", "k_d", "k_c", "c_d", "c_c", "te")
SOLVER_FIELDS = {
    "harmonics": int,
    "samples": int,
    "subharmonic": int,
    "omega_min": float,
    "omega_max": float,
    "max_points": int,
}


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


def model_from_dict(cfg: dict) -> TorsionalGearPair:
    """Build the model from a parsed config dict (see module docstring)."""
    _check_keys("", cfg, {"preset", "model", "physical", "solver"})
    if "physical" in cfg and ("model" in cfg or "preset" in cfg):
        raise _bad("physical", "...", "[physical] alone, without preset or [model]")
    if "physical" in cfg:
        phys = cfg["physical"]
        if not isinstance(phys, dict):
            raise _bad("physical", phys, "a table")
        _check_keys("physical.", phys, set(PHYSICAL_SCALARS) | set(PHYSICAL_SERIES))
        kw: dict[str, Any] = {}
        for k, v in phys.items():
            kw[k] = _number(f"physical.{k}", v) if k in PHYSICAL_SCALARS else jnp.asarray(_series(f"physical.{k}", v))
        for req in ("Ip", "Ig", "lam_pd", "lam_gd", "k_d", "c_d", "Tp", "backlash"):
            if req not in kw:
                raise _bad(f"physical.{req}", None, "a value (required)")
        try:
            return TorsionalGearPair.from_physical(**kw)
        except ValueError as e:
            raise ValueError(f"config key 'physical.{_refused_field(e, phys)}': {e}") from None
    name = cfg.get("preset", "ch3-baseline")
    if not isinstance(name, str) or name not in PRESETS:
        raise _bad("preset", name, f"one of {list(PRESETS)}")
    model = preset(name)
    fields = cfg.get("model", {})
    if not isinstance(fields, dict):
        raise _bad("model", fields, "a table")
    _check_keys("model.", fields, set(SCALAR_FIELDS) | set(SERIES_FIELDS))
    base = {f: getattr(model, f) for f in SCALAR_FIELDS + SERIES_FIELDS}
    if "Tp" in fields and "Tg" not in fields:
        base["Tg"] = None  # keep T̃g = η T̃p when only T̃p changes
    if "eta" in fields and "Tg" not in fields:
        base["Tg"] = None
    for k, v in fields.items():
        base[k] = _number(f"model.{k}", v) if k in SCALAR_FIELDS else jnp.asarray(_series(f"model.{k}", v))
    try:
        return TorsionalGearPair(**base)
    except ValueError as e:  # a value the model refuses: name it by its key path
        raise ValueError(f"config key 'model.{_refused_field(e, fields)}': {e}") from None


def solver_options(cfg: dict) -> dict:
    """The validated ``[solver]`` table (CLI defaults)."""
    table = cfg.get("solver", {})
    if not isinstance(table, dict):
        raise _bad("solver", table, "a table")
    _check_keys("solver.", table, set(SOLVER_FIELDS))
    out = {}
    for k, v in table.items():
        typ = SOLVER_FIELDS[k]
        if typ is int:
            if isinstance(v, bool) or not isinstance(v, int):
                raise _bad(f"solver.{k}", v, "an integer")
            out[k] = v
        else:
            out[k] = _number(f"solver.{k}", v)
    return out


def load_config(spec: str) -> tuple[TorsionalGearPair, dict]:
    """A preset name or a path to a TOML config → ``(model, solver options)``."""
    if spec in PRESETS:
        return preset(spec), {}
    path = pathlib.Path(spec)
    if not path.suffix == ".toml" or not path.is_file():
        raise ValueError(f"{spec!r} is neither a preset nor an existing .toml config; presets: {', '.join(PRESETS)}")
    try:
        cfg = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as e:
        raise ValueError(f"config {spec!r} is not valid TOML: {e}") from None
    return model_from_dict(cfg), solver_options(cfg)
