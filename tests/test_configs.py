"""The example configs in examples/configs load, resolve as documented and run."""

import json
import pathlib
import re

import pytest

from hypoidjax.cli import main
from hypoidjax.io.config import (
    INTEGRATION_OPTIONS,
    PHYSICAL_FIELDS,
    SCALAR_FIELDS,
    SERIES_FIELDS,
    SOLVER_OPTIONS,
    resolve,
    resolve_config,
)


ROOT = pathlib.Path(__file__).resolve().parent.parent
EXAMPLES = sorted((ROOT / "examples" / "configs").glob("*.toml"))
# R = 8 and the default buffer: the compiled continuation of tests/test_cli_frf.py is reused.
QUICK = ["--harmonics", "8", "--omega-min", "0.3", "--omega-max", "0.4", "--quiet"]
# Examples whose model has another pytree structure (scales, longer series) compile afresh;
# the geared rotor takes half a minute to build and minutes to compile.
OWN_COMPILE = {"physical_table_3_2", "dimensionless_custom", "geared_rotor_ch5"}
SLOW_BUILD = {"geared_rotor_ch5"}
RUNS = [pytest.param(p, marks=pytest.mark.slow) if p.stem in OWN_COMPILE else p for p in EXAMPLES]
LOADS = [pytest.param(p, marks=pytest.mark.slow) if p.stem in SLOW_BUILD else p for p in EXAMPLES]


def test_there_are_examples():
    assert len(EXAMPLES) >= 4


@pytest.mark.parametrize("path", LOADS, ids=lambda p: p.stem)
def test_example_loads_and_dumps_a_config_that_loads_back(path, capsys):
    config = resolve_config(str(path))
    assert config.system.ndof >= 1
    assert main(["frf", str(path), "--dump-config"]) == 0
    import tomllib

    again = resolve(tomllib.loads(capsys.readouterr().out))
    assert again.kind == config.kind
    if config.kind == "torsional":
        assert again.system.to_dict() == config.system.to_dict()  # repr floats round-trip exactly


@pytest.mark.parametrize("path", RUNS, ids=lambda p: p.stem)
def test_example_quick_frf_run(path, tmp_path):
    out = tmp_path / path.stem
    quick = ["--harmonics", "3", "--hz-min", "200", "--hz-max", "210", "--quiet"] if "rotor" in path.stem else QUICK
    assert main(["frf", str(path), "--out", str(out), *quick]) == 0
    rec = json.loads((out / "run.json").read_text())
    assert rec["result"] == "successful" and rec["points"] > 2
    assert rec["solver"]["harmonics"] == int(quick[1])
    header = (out / "branch.csv").read_text().splitlines()[0].split(",")
    assert header[0] == "omega" and "stable" in header
    if rec["kind"] == "torsional":
        assert header[:4] == ["omega", "mean", "rms", "stable"]
    if rec.get("scales"):
        assert {"frequency_hz", "rms_um"} <= set(header)
    if rec["kind"] == "geared-rotor":
        assert {"mesh_frequency_hz", "dynamic_mesh_force_N", "bearing1_radial_rms_N"} <= set(header)
        assert rec["units"]["mesh_frequency_hz"] == "Hz"


def test_physical_example_derives_the_dimensionless_model():
    c = resolve_config(str(ROOT / "examples/configs/physical_table_3_2.toml"))
    m = c.system
    assert float(m.scales.omega_n) == pytest.approx(4635.34, rel=1e-5)  # sqrt(kd1/me1), Table 3.2 inputs
    assert float(m.eta) == pytest.approx(0.03 * 0.1119**2 / (0.08 * 0.026**2))
    assert float(m.zeta) == pytest.approx(0.03, rel=1e-6)  # c_d chosen for ζ = 0.03
    # Tg derived as (λgd1/λpd1) Tp, i.e. T̃g = η T̃p in the dimensionless model.
    assert float(m.Tg) == pytest.approx(float(m.eta) * float(m.Tp))
    assert "physical.Tg" in c.derived


def test_heavy_load_example_records_the_derived_gear_torque():
    c = resolve_config(str(ROOT / "examples/configs/heavy_load.toml"))
    assert float(c.system.Tg) == pytest.approx(0.75 * 0.3)
    assert c.record()["derived"]["model.Tg"].startswith("eta * Tp = 0.225")


def test_schema_doc_lists_every_key():
    doc = (ROOT / "docs" / "configs.md").read_text()
    keys = [*SOLVER_OPTIONS, *INTEGRATION_OPTIONS, *PHYSICAL_FIELDS, *SCALAR_FIELDS, *SERIES_FIELDS]
    missing = [k for k in keys if not re.search(rf"`{re.escape(k)}`", doc)]
    assert not missing


def test_integration_table_feeds_sweep_and_simulate_under_the_command_line():
    from hypoidjax.cli import build_parser
    from hypoidjax.cli._integration import integration_options, integration_settings

    path = str(ROOT / "examples/configs/sweep_up.toml")
    config = resolve_config(path)
    for command in (["simulate", path, "--omega", "0.45"], ["sweep", path]):
        args = build_parser().parse_args([*command, "--out", "o", "--transient", "60", "--samples", "32"])
        s = integration_settings(args, config)
        assert s["n_transient"] == 60 and s["samples_per_period"] == 32  # typed
        assert s["n_record"] == 48 and s["solver"] == "dopri8" and s["atol"] == 1e-9  # from [integration]
        assert s["max_steps"] == 1_000_000  # default
        opts = integration_options(s)
        assert opts.n_transient == 60 and float(opts.atol) == 1e-9
    assert config.settings("solver")["omega_min"] == 0.3  # the sweep range from [solver]


@pytest.mark.slow
def test_design_example_runs_optimize_and_improves(tmp_path):
    """`hypoidjax optimize` on the shipped design config: files written, objective not worse."""
    path = ROOT / "examples/configs/design_damping.toml"
    out = tmp_path / "design"
    assert main(["optimize", str(path), "--out", str(out), "--steps", "4", "--quiet"]) == 0
    rec = json.loads((out / "optimum.json").read_text())
    assert rec["objective"] <= rec["initial_objective"]
    assert set(rec["optimum"]) == {"zeta", "rk"}
    assert 0.01 <= rec["optimum"]["zeta"] <= 0.1 and 0.5 <= rec["optimum"]["rk"] <= 2.0
    assert (out / "history.csv").read_text().splitlines()[0].startswith("iteration")
    assert (out / "design.png").stat().st_size > 10_000
