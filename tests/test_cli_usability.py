"""The CLI guides and never loses work: listings, help, output checks before computing,
atomic writes, resumable sweeps, --dump-config and error messages that name what was typed."""

import csv
import io
import json
import os

import numpy as np
import pytest
import tomllib

import hypoidjax
from hypoidjax.cli import COMMANDS, build_parser, main
from hypoidjax.cli._common import Progress
from hypoidjax.io import OutputError, prepare_output_dir, read_csv, write_csv, write_json
from hypoidjax.io.config import resolve


TINY = ["--transient", "20", "--record", "4", "--samples", "16", "--rtol", "1e-7", "--atol", "1e-7"]


def _one_error_line(capsys) -> str:
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert "Traceback" not in err
    return lines[0]


def test_presets_and_studies_listings(capsys):
    assert main(["presets"]) == 0
    out = capsys.readouterr().out.splitlines()
    names = [line.split()[0] for line in out]
    assert names == list(hypoidjax.presets.PRESETS)
    assert all(len(line.split(maxsplit=1)) == 2 for line in out)  # every name has a description
    assert main(["studies"]) == 0
    out = capsys.readouterr().out.splitlines()
    from hypoidjax.studies import STUDIES

    assert [line.split()[0] for line in out] == [s.NAME for s in STUDIES]
    assert all(s.DESCRIPTION in line for s, line in zip(STUDIES, out))


def test_the_command_exits_promptly_with_its_code_and_its_output_flushed(tmp_path):
    """``python -m hypoidjax`` (the console script's `entry`) skips the interpreter teardown:
    what it printed still arrives whole, an atexit handler still runs, and the code is kept."""
    import subprocess
    import sys

    marker = tmp_path / "atexit-ran"
    code = (
        "import atexit, pathlib, sys; atexit.register(pathlib.Path(sys.argv[1]).touch); "
        "sys.argv = ['hypoidjax'] + sys.argv[2:]; from hypoidjax.cli import entry; entry()"
    )
    ok = subprocess.run([sys.executable, "-c", code, str(marker), "presets"], capture_output=True, text=True)
    assert ok.returncode == 0 and marker.exists()
    assert [line.split()[0] for line in ok.stdout.splitlines()] == list(hypoidjax.presets.PRESETS)
    bad = subprocess.run(
        [sys.executable, "-m", "hypoidjax", "frf", "no-such-preset", "--out", str(tmp_path / "o")],
        capture_output=True,
        text=True,
    )
    assert bad.returncode == 2 and "no-such-preset" in bad.stderr and "Traceback" not in bad.stderr


def _subparsers():
    parser = build_parser()
    action = next(a for a in parser._actions if a.dest == "command")
    return action.choices


def test_every_command_is_registered_with_help():
    subs = _subparsers()
    assert {"frf", "sweep", "simulate", "sensitivity", "optimize", "study", "presets", "studies"} == set(subs)
    assert len(COMMANDS) == len(subs)
    for name, p in subs.items():
        text = p.format_help()
        assert text.strip(), name
        if name in ("sweep", "simulate", "study", "sensitivity"):
            assert "--out DIR" in text and "(required" in text, name


@pytest.mark.parametrize(
    "command, needles",
    [
        (
            "frf",
            ["--harmonics", "default 16", "[dimensionless Ω]", "--dump-config", "--no-cache", "[solver] omega_min"],
        ),
        ("sweep", ["--omega-min", "--resume", "--quiet", "default 300", "[periods]", "[integration] rtol"]),
        ("simulate", ["--omega OMEGA", "required", "--lyapunov-periods", "default 200", "default 64"]),
    ],
)
def test_help_shows_required_options_defaults_and_units(command, needles):
    text = " ".join(_subparsers()[command].format_help().split())
    for needle in needles:
        assert needle in text, (command, needle)


@pytest.fixture
def no_compute(monkeypatch):
    """Fail the test if a solver is called."""

    def refuse(*a, **k):
        raise AssertionError("computed before validating the output folder")

    for name in ("continuation", "sequential_sweep", "steady_state"):
        monkeypatch.setattr(hypoidjax, name, refuse)


@pytest.mark.parametrize("command", ["frf", "sweep", "simulate"])
def test_out_that_is_a_file_is_one_line_exit_2_before_computing(tmp_path, capsys, no_compute, command):
    target = tmp_path / "taken"
    target.write_text("not a folder")
    extra = {"frf": [], "sweep": ["--omega-min", "0.4", "--omega-max", "0.5"], "simulate": ["--omega", "0.5"]}
    assert main([command, "ch3-baseline", "--out", str(target), *extra[command]]) == 2
    line = _one_error_line(capsys)
    assert str(target) in line and "file" in line
    assert target.read_text() == "not a folder"


@pytest.mark.skipif(hasattr(os, "geteuid") and os.geteuid() == 0, reason="root writes anywhere")
def test_unwritable_out_is_one_line_exit_2(tmp_path, capsys, no_compute):
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    try:
        assert main(["frf", "ch3-baseline", "--out", str(locked / "run")]) == 2
        line = _one_error_line(capsys)
        assert str(locked / "run") in line
        assert main(["sweep", "ch3-baseline", "--omega-min", "0.4", "--omega-max", "0.5", "--out", str(locked)]) == 2
        assert str(locked) in _one_error_line(capsys)
    finally:
        locked.chmod(0o700)


def test_out_below_a_file_is_one_line_exit_2(tmp_path, capsys, no_compute):
    (tmp_path / "f").write_text("")
    bad = tmp_path / "f" / "run"
    assert main(["frf", "ch3-baseline", "--out", str(bad)]) == 2
    line = _one_error_line(capsys)
    assert f"cannot create output folder '{bad}'" in line


def test_prepare_output_dir_creates_parents(tmp_path):
    p = prepare_output_dir(tmp_path / "a" / "b")
    assert p.is_dir()
    with pytest.raises(OutputError, match="is an existing file"):
        (tmp_path / "f").write_text("")
        prepare_output_dir(tmp_path / "f")


def test_writers_are_atomic_and_serialise_arrays(tmp_path):
    path = tmp_path / "t.csv"
    write_csv(path, [{"a": 1.0, "b": True}], ["a", "b"])
    before = path.read_bytes()
    with pytest.raises(ValueError):  # a key outside the header: nothing replaces the old file
        write_csv(path, [{"a": 2.0, "zzz": 1}], ["a", "b"])
    assert path.read_bytes() == before == b"a,b\r\n1,1\r\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["t.csv"]  # no temporary file left
    write_json(tmp_path / "r.json", {"x": np.float64(0.5), "v": np.arange(3), "nan": float("nan"), "j": np.bool_(1)})
    assert json.loads((tmp_path / "r.json").read_text()) == {"x": 0.5, "v": [0, 1, 2], "nan": None, "j": True}
    assert read_csv(path) == [{"a": "1", "b": "1"}]


def test_progress_is_rate_limited_off_a_terminal_and_quiet_silences_it():
    stream = io.StringIO()
    p = Progress("sweep", interval=3600.0, stream=stream)
    for i in range(1, 101):
        p(i, 100)
    lines = stream.getvalue().splitlines()
    assert len(lines) == 2 and lines[0].startswith("sweep: 1/100") and lines[1].startswith("sweep: 100/100")
    quiet = io.StringIO()
    q = Progress("sweep", quiet=True, stream=quiet)
    for i in range(1, 11):
        q(i, 10)
    assert quiet.getvalue() == ""


def test_dump_config_round_trips_and_echoes_the_derived_rule(tmp_path, capsys):
    cfg = tmp_path / "load.toml"
    cfg.write_text('preset = "ch3-baseline"\n[model]\nTp = 0.3\n[solver]\nharmonics = 8\n')
    assert main(["frf", str(cfg), "--dump-config", "--omega-max", "1.7"]) == 0
    text = capsys.readouterr().out
    assert "# derived: model.Tg = eta * Tp" in text
    doc = tomllib.loads(text)
    assert doc["solver"]["harmonics"] == 8 and doc["solver"]["omega_max"] == 1.7 and doc["solver"]["omega_min"] == 0.2
    assert doc["integration"]["n_transient"] == 300
    assert doc["model"]["Tg"] == pytest.approx(0.75 * 0.3)  # T̃g = η T̃p with the baseline η
    again = resolve(doc)
    assert again.system.to_dict() == resolve(tomllib.loads(cfg.read_text())).system.to_dict()


@pytest.mark.parametrize(
    "text, key",
    [
        ("[model]\nTq = 1.0\n", "model.Tq"),
        ("[solver]\nharmonics = 2.5\n", "solver.harmonics"),
        ("[integration]\nsolver = 'euler'\n", "integration.solver"),
        ("[model]\nkind = 'gearbox'\n", "model.kind"),
        ("[scales]\nomega_n = 100.0\n", "scales.backlash"),
        ("[physical]\nIp = 0.03\n", "physical.Ig"),
    ],
)
def test_config_errors_name_the_key(tmp_path, capsys, no_compute, text, key):
    cfg = tmp_path / "bad.toml"
    cfg.write_text(text)
    assert main(["frf", str(cfg), "--out", str(tmp_path / "o")]) == 2
    assert f"config key '{key}'" in _one_error_line(capsys)


def test_cli_option_errors_name_the_option(tmp_path, capsys, no_compute):
    assert main(["frf", "ch3-baseline", "--out", str(tmp_path), "--samples", "4", "--harmonics", "8"]) == 2
    assert "--samples" in _one_error_line(capsys)
    assert main(["frf", "ch3-baseline", "--out", str(tmp_path), "--omega-min", "2", "--omega-max", "1"]) == 2
    assert "--omega-min" in _one_error_line(capsys)
    assert main(["simulate", "ch3-baseline", "--omega", "0.5", "--out", str(tmp_path), "--rtol", "-1"]) == 2
    assert "--rtol" in _one_error_line(capsys)
    assert main(["frf", "no-such-preset", "--out", str(tmp_path)]) == 2
    assert "hypoidjax presets" in _one_error_line(capsys)
    assert main(["sweep", "ch3-baseline", "--omega-min", "1.0", "--omega-max", "0.5", "--out", str(tmp_path)]) == 2
    assert "--omega-min / --omega-max" in _one_error_line(capsys)
    assert (
        main(
            ["sweep", "ch3-baseline", "--omega-min", "0.4", "--omega-max", "0.5", "--step", "0", "--out", str(tmp_path)]
        )
        == 2
    )
    assert "--step" in _one_error_line(capsys)


SWEEP = ["sweep", "ch3-baseline", "--direction", "up", "--omega-min", "0.4", "--omega-max", "0.7", "--step", "0.1"]


def test_sweep_resume_skips_finished_points_and_matches_an_unbroken_run(tmp_path, monkeypatch, capsys):
    full = tmp_path / "full"
    assert main([*SWEEP, "--chunk", "2", "--out", str(full), "--quiet", *TINY]) == 0
    reference = list(csv.DictReader(open(full / "sweep.csv")))
    assert [float(r["omega"]) for r in reference] == pytest.approx([0.4, 0.5, 0.6, 0.7])

    real = hypoidjax.sequential_sweep
    calls = []

    def interrupted_after_one_chunk(system, omegas, *a, **k):
        if calls:
            raise KeyboardInterrupt
        calls.append(np.asarray(omegas))
        return real(system, omegas, *a, **k)

    part = tmp_path / "part"
    monkeypatch.setattr(hypoidjax, "sequential_sweep", interrupted_after_one_chunk)
    assert main([*SWEEP, "--chunk", "2", "--out", str(part), "--quiet", *TINY]) == 130
    assert "--resume" in capsys.readouterr().err
    assert len(list(csv.DictReader(open(part / "sweep.csv")))) == 2  # the finished chunk is on disk

    resumed = []

    def counting(system, omegas, *a, **k):
        resumed.append(np.asarray(omegas))
        return real(system, omegas, *a, **k)

    monkeypatch.setattr(hypoidjax, "sequential_sweep", counting)
    assert main([*SWEEP, "--chunk", "2", "--out", str(part), "--resume", *TINY]) == 0
    assert "resuming after 2/4" in capsys.readouterr().err
    assert len(resumed) == 1 and resumed[0] == pytest.approx([0.6, 0.7])  # only the unfinished points
    rows = list(csv.DictReader(open(part / "sweep.csv")))
    for a, b in zip(rows, reference):
        assert float(a["omega"]) == float(b["omega"])
        assert float(a["rms"]) == pytest.approx(float(b["rms"]), rel=1e-9)  # same start states as unbroken
    assert (part / "sweep.png").stat().st_size > 1000

    # A different sweep in the same folder is refused by name.
    assert main([*SWEEP[:-2], "--step", "0.05", "--chunk", "2", "--out", str(part), "--resume", *TINY]) == 2
    assert "different sweep" in _one_error_line(capsys)


def test_frequency_bounds_in_hz_and_their_precedence(tmp_path, capsys, no_compute):
    from types import SimpleNamespace

    from hypoidjax.cli._common import frequency_range

    system = SimpleNamespace(hz_to_omega=lambda f: f / 100.0)
    s = {"hz_min": 200.0, "hz_max": 300.0, "omega_min": 0.2, "omega_max": 2.5}
    frequency_range(system, s, {})  # the config's Hz bounds replace the default Ω bounds
    assert (s["omega_min"], s["omega_max"]) == (2.0, 3.0)
    s = {"hz_min": 200.0, "hz_max": 300.0, "omega_min": 1.5, "omega_max": 2.5}
    frequency_range(system, s, {"omega_min": 1.5})  # a typed Ω bound wins over the config's Hz bound
    assert (s["omega_min"], s["omega_max"]) == (1.5, 3.0)
    assert main(["frf", "ch3-baseline", "--out", str(tmp_path), "--hz-min", "100"]) == 2
    line = _one_error_line(capsys)
    assert "--hz-min" in line and "physical scales" in line


def test_study_refusals_are_one_line(tmp_path, capsys):
    assert main(["study", "no-such-study", "--out", str(tmp_path)]) == 2
    line = _one_error_line(capsys)
    assert "no-such-study" in line and "ch3-validation" in line
    (tmp_path / "f").write_text("")
    assert main(["study", "ch3-validation", "--quick", "--out", str(tmp_path / "f")]) == 2
    assert str(tmp_path / "f") in _one_error_line(capsys)


def test_bad_out_fails_before_the_inputs_are_loaded(tmp_path, capsys, monkeypatch):
    import hypoidjax.io.config as config_module

    def refuse(*a, **k):
        raise AssertionError("loaded the config before checking --out")

    monkeypatch.setattr(config_module, "resolve_config", refuse)
    (tmp_path / "f").write_text("")
    assert main(["frf", "ch3-baseline", "--out", str(tmp_path / "f" / "deeper")]) == 2
    assert "is a file" in _one_error_line(capsys)
    assert (tmp_path / "f").is_file()
    assert main(["sweep", "ch3-baseline", "--out", str(tmp_path / "f")]) == 2
    assert "existing file" in _one_error_line(capsys)


def test_design_table_is_left_to_optimize():
    assert resolve({"design": {"parameters": ["zeta"]}, "model": {"Tp": 0.2}}).system.Tp == 0.2
    with pytest.raises(ValueError, match="config key 'designs'"):
        resolve({"designs": {}})


def test_a_closed_output_pipe_ends_the_command_quietly(monkeypatch, capsys):
    # `hypoidjax presets | head -3`: the reader goes away; no "error: [Errno 32] Broken pipe".
    class ClosedPipe(io.StringIO):
        def write(self, s):
            raise BrokenPipeError(32, "Broken pipe")

    monkeypatch.setattr("sys.stdout", ClosedPipe())
    assert main(["presets"]) == 141
    assert capsys.readouterr().err == ""
