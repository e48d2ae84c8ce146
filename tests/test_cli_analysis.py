"""``hypoidjax sweep`` and ``hypoidjax simulate`` write what the issue specifies."""

import csv
import json

import pytest

from hypoidjax.cli import main


FAST = ["--transient", "60", "--record", "12", "--samples", "32"]


def test_sweep_writes_csv_and_plot(tmp_path, capsys):
    rc = main(
        [
            "sweep",
            "ch3-baseline",
            "--direction",
            "down",
            "--omega-min",
            "0.4",
            "--omega-max",
            "0.6",
            "--step",
            "0.1",
            "--chunk",
            "2",
            "--out",
            str(tmp_path),
            "--quiet",
            *FAST,
        ]
    )
    assert rc == 0
    lines = (tmp_path / "sweep.csv").read_text().splitlines()
    assert lines[0].startswith("omega,mean,rms,xmax,xmin,period,impact")
    rows = list(csv.DictReader(lines))
    assert [float(r["omega"]) for r in rows] == pytest.approx([0.6, 0.5, 0.4])
    assert rows[-1]["period"] == "1" and rows[-1]["impact"] == "none"  # linear at Ω = 0.4
    assert (tmp_path / "sweep.png").stat().st_size > 1000
    assert capsys.readouterr().err == ""  # --quiet: no progress line


def test_simulate_writes_summary_and_figures(tmp_path):
    rc = main(
        ["simulate", "ch3-baseline", "--omega", "0.45", "--lyapunov-periods", "20", "--out", str(tmp_path), *FAST]
    )
    assert rc == 0
    s = json.loads((tmp_path / "summary.json").read_text())
    assert {"period", "impact", "mean", "rms", "lyapunov"} <= set(s)
    assert s["period"] == 1 and s["impact"] == "none" and s["lyapunov"] < 0
    assert s["mean"] == pytest.approx(1.175, abs=0.01)  # static deflection 1 + T̃p(1+η)
    for name in ("phase_plane", "poincare", "spectrum"):
        assert (tmp_path / f"{name}.png").stat().st_size > 1000


def test_bad_input_is_one_line_error(tmp_path, capsys):
    assert main(["simulate", "no-such-preset", "--omega", "1.0", "--out", str(tmp_path)]) == 2
    assert "no-such-preset" in capsys.readouterr().err
    assert main(["sweep", "ch3-baseline", "--omega-min", "1.0", "--omega-max", "0.5", "--out", str(tmp_path)]) == 2
