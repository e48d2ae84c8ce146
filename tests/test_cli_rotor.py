"""``hypoidjax sweep`` and ``hypoidjax simulate`` on the geared rotor: refused input, files and
units, an interrupted sweep resumed, and the time integration's dynamic mesh force against the
harmonic balance of the same system."""

import csv
import json

import numpy as np
import pytest

import hypoidjax as hj
import hypoidjax.cli.sweep as sweep_module
import hypoidjax.io.config as config_module
from hypoidjax._solvers.observables import observable_statistics
from hypoidjax.cli import main


FAST = ["--transient", "10", "--record", "4", "--samples", "32", "--no-cache", "--quiet"]
SWEEP = ["sweep", "ch5-light-ti", "--hz-min", "195", "--hz-max", "205", "--hz-step", "10", *FAST]
#: Settled steady states for the comparison with the harmonic balance.
SETTLED = ["--transient", "300", "--record", "10", "--samples", "128", "--rtol", "1e-10", "--atol", "1e-10"]
HB = hj.HarmonicBalance(8)


def _rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def _error(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    return err[0]


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["sweep", "ch3-baseline", "--hz-min", "10", "--hz-max", "20"], "--hz-min"),
        (["sweep", "ch5-light-ti", "--hz-min", "300", "--hz-max", "200"], "--hz-min / --hz-max"),
        (["sweep", "ch5-light-ti", "--hz-min", "100", "--hz-max", "200", "--hz-step", "0"], "--hz-step"),
        (["sweep", "ch5-light-ti", "--hz-min", "100", "--hz-max", "200", "--hz-step", "-5"], "--hz-step"),
        (["simulate", "ch3-baseline", "--frequency", "100"], "--frequency"),
        (["simulate", "ch5-heavy-tv", "--frequency", "-1"], "--frequency got -1.0"),
    ],
)
def test_bad_frequencies_are_refused_by_option_before_computing(tmp_path, capsys, monkeypatch, argv, needle):
    def refuse(*a, **k):
        raise AssertionError("computed before refusing the input")

    monkeypatch.setattr(sweep_module, "observed_steady_state", refuse)
    monkeypatch.setattr(hj, "sequential_sweep", refuse)
    assert main([*argv, "--out", str(tmp_path / "o")]) == 2
    assert needle in _error(capsys)


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["sweep", "ch5-light-ti", "--hz-min", "100", "--hz-max", "200", "--hz-step", "0"], "--hz-step got 0.0"),
        (["sweep", "ch5-light-ti", "--hz-min", "300", "--hz-max", "200"], "--hz-min / --hz-max"),
        (["sweep", "ch5-light-ti", "--step", "-0.1"], "--step got -0.1"),
        (["sweep", "ch5-light-ti", "--chunk", "0"], "--chunk got 0"),
        (["simulate", "ch5-heavy-tv", "--frequency", "-1"], "--frequency got -1.0"),
        (["simulate", "ch5-heavy-tv", "--omega", "nan"], "--omega got nan"),
        (["frf", "ch5-light-ti", "--hz-min", "-5"], "'solver.hz_min' got -5.0"),
        (["frf", "ch5-light-ti", "--omega-min", "2", "--omega-max", "1"], "--omega-min / --omega-max"),
    ],
)
def test_typed_values_no_model_accepts_are_refused_before_the_model_is_built(
    tmp_path, capsys, monkeypatch, argv, needle
):
    # Building a geared rotor takes seconds (12 s for ch5-light-ti in the test run): a sign or
    # an order wrong on the command line is refused first.
    def refuse(*a, **k):
        raise AssertionError("built the model before refusing the input")

    monkeypatch.setattr(config_module, "resolve_config", refuse)
    assert main([*argv, "--out", str(tmp_path / "o")]) == 2
    assert needle in _error(capsys)


def test_simulate_takes_one_frequency(tmp_path):
    with pytest.raises(SystemExit) as e:
        main(["simulate", "ch5-light-ti", "--omega", "1", "--frequency", "200", "--out", str(tmp_path)])
    assert e.value.code == 2


def test_rotor_sweep_writes_si_columns_and_resumes_after_an_interrupt(tmp_path, monkeypatch, capsys):
    full = tmp_path / "full"
    assert main([*SWEEP, "--out", str(full)]) == 0
    rows = _rows(full / "sweep.csv")
    header = list(rows[0])
    assert header[:4] == ["omega", "mesh_frequency_hz", "dynamic_mesh_force_N", "dynamic_mesh_force_max_N"]
    assert header[-3:] == ["period", "impact", "ok"]
    for b in range(1, 5):
        assert {f"bearing{b}_axial_rms_N", f"bearing{b}_radial_mean_N", f"bearing{b}_moment_max_Nm"} <= set(header)
    assert {"dte_rms_m", "mesh_force_mean_N", "mesh_deflection_min_m"} <= set(header)
    np.testing.assert_allclose([float(r["mesh_frequency_hz"]) for r in rows], [195.0, 205.0], rtol=1e-12)
    assert all(r["ok"] == "1" for r in rows)
    for r in rows:
        # the dynamic mesh force is the RMS of F_m - mean, below its peak max |F_m - mean|
        rms, peak = float(r["dynamic_mesh_force_N"]), float(r["dynamic_mesh_force_max_N"])
        assert 0 < rms < peak
        assert float(r["mesh_force_min_N"]) < float(r["mesh_force_mean_N"]) < float(r["mesh_force_max_N"])
        assert float(r["mesh_force_rms_N"]) == rms
    assert (full / "sweep.png").stat().st_size > 1000

    part = tmp_path / "part"
    real, calls = sweep_module.observed_steady_state, []

    def interrupted_after_one_point(*a, **k):
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(*a, **k)

    monkeypatch.setattr(sweep_module, "observed_steady_state", interrupted_after_one_point)
    assert main([*SWEEP, "--chunk", "1", "--out", str(part)]) == 130
    assert "--resume" in _error(capsys)
    assert len(_rows(part / "sweep.csv")) == 1
    monkeypatch.setattr(sweep_module, "observed_steady_state", real)
    assert main([*SWEEP, "--chunk", "1", "--out", str(part), "--resume"]) == 0
    resumed = _rows(part / "sweep.csv")
    for a, b in zip(resumed, rows, strict=True):
        for key in header:
            if key not in ("period", "impact", "ok"):
                np.testing.assert_allclose(float(a[key]), float(b[key]), rtol=1e-9, err_msg=key)
    assert main([*SWEEP, "--hz-max", "215", "--chunk", "1", "--out", str(part), "--resume"]) == 2
    assert "different sweep" in _error(capsys)


def _hbm_mesh_force(rotor, hz):
    w = rotor.hz_to_omega(hz)
    sol = hj.solve_hbm(rotor, w, HB)
    assert bool(sol.converged)
    stats = observable_statistics(rotor, HB, sol.coeffs, w)
    # no contact loss: the comparison is at a non-impacting frequency
    assert float(stats["mesh_deflection"]["min"]) > float(rotor.mesh.backlash)
    return stats["mesh_force"]


@pytest.fixture(scope="module")
def light():
    return hj.preset("ch5-light-ti")


@pytest.mark.slow
def test_sweep_dynamic_mesh_force_matches_harmonic_balance(tmp_path, light):
    """NI sweep (down) against HBM at 200 and 260 Hz, both without contact loss: within 0.5 %."""
    argv = ["sweep", "ch5-light-ti", "--hz-min", "200", "--hz-max", "260", "--hz-step", "60", "--direction", "down"]
    assert main([*argv, *SETTLED, "--quiet", "--no-cache", "--out", str(tmp_path)]) == 0
    rows = _rows(tmp_path / "sweep.csv")
    assert [float(r["mesh_frequency_hz"]) for r in rows] == pytest.approx([260.0, 200.0])
    for r in rows:
        assert r["impact"] == "none"
        hbm = _hbm_mesh_force(light, float(r["mesh_frequency_hz"]))
        np.testing.assert_allclose(float(r["dynamic_mesh_force_N"]), float(hbm["rms"]), rtol=5e-3)
        np.testing.assert_allclose(float(r["dynamic_mesh_force_max_N"]), float(hbm["peak"]), rtol=5e-3)
        np.testing.assert_allclose(float(r["mesh_force_mean_N"]), float(hbm["mean"]), rtol=5e-3)


@pytest.mark.slow
def test_simulate_spectrum_mesh_line_matches_harmonic_balance(tmp_path, light):
    """The spectrum's line at the mesh frequency is the first harmonic of F_m from the HBM (0.5 %)."""
    argv = ["simulate", "ch5-light-ti", "--frequency", "200", "--lyapunov-periods", "20"]
    assert main([*argv, *SETTLED, "--quiet", "--no-cache", "--out", str(tmp_path)]) == 0
    run = json.loads((tmp_path / "run.json").read_text())
    hbm = _hbm_mesh_force(light, 200.0)
    spec = _rows(tmp_path / "spectrum.csv")
    f = np.array([float(r["frequency_hz"]) for r in spec])
    a = np.array([float(r["dynamic_mesh_force_amplitude_N"]) for r in spec])
    i = int(np.argmin(np.abs(f - 200.0)))
    assert f[i] == pytest.approx(200.0)
    np.testing.assert_allclose(a[i], float(hbm["amplitudes"][0]), rtol=5e-3)
    np.testing.assert_allclose(run["mesh_force_harmonics"][0]["amplitude_N"], float(hbm["amplitudes"][0]), rtol=5e-3)
    np.testing.assert_allclose(run["dynamic_mesh_force_N"], float(hbm["rms"]), rtol=5e-3)
    assert run["mesh_frequency_hz"] == pytest.approx(200.0) and run["impact"] == "none"
    assert run["units"]["dynamic_mesh_force_N"].startswith("N") and run["units"]["lyapunov_per_s"] == "1/s"


@pytest.mark.slow
def test_simulate_time_varying_bearings_writes_si_series(tmp_path):
    argv = ["simulate", "ch5-heavy-tv", "--frequency", "300", "--lyapunov-periods", "2", *FAST]
    assert main([*argv, "--out", str(tmp_path)]) == 0
    run = json.loads((tmp_path / "run.json").read_text())
    assert run["source"] == "ch5-heavy-tv" and run["mesh_frequency_hz"] == pytest.approx(300.0)
    assert run["units"]["observables"]["bearing2_axial"] == "N"
    assert run["units"]["observables"]["bearing2_moment"] == "N m"
    series = _rows(tmp_path / "timeseries.csv")
    assert len(series) == 4 * 32
    assert list(series[0])[:3] == ["t_s", "theta_E_rad", "x_p_m"]
    assert {"mesh_force_N", "mesh_deflection_m", "dte_m"} <= set(series[0])
    t = np.array([float(r["t_s"]) for r in series])
    np.testing.assert_allclose(np.diff(t), 1 / (300.0 * 32), rtol=1e-6)  # samples in seconds (CSV: 10 digits)
    force = np.array([float(r["mesh_force_N"]) for r in series])
    np.testing.assert_allclose(np.sqrt(np.mean((force - force.mean()) ** 2)), run["dynamic_mesh_force_N"], rtol=1e-7)
    spec = _rows(tmp_path / "spectrum.csv")
    assert float(spec[1]["frequency_hz"]) == pytest.approx(300.0 / 4)  # resolution: mesh frequency / periods
    for name in ("time_series", "phase_plane", "poincare", "spectrum"):
        assert (tmp_path / f"{name}.png").stat().st_size > 1000
