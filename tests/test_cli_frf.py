"""The main job: ``hypoidjax frf PRESET_OR_CONFIG --out DIR`` writes its three files."""

import csv
import json

from hypoidjax.cli import main


def test_frf_cli_writes_branch_plot_and_record_solving_once(tmp_path, monkeypatch):
    import hypoidjax as hj

    calls = []
    timed = hj.timed_continuation

    def counted(*a, **k):
        calls.append(a[1:3])
        return timed(*a, **k)

    def refuse(*a, **k):
        raise AssertionError("frf must not run a second, untimed continuation")

    monkeypatch.setattr(hj, "timed_continuation", counted)
    monkeypatch.setattr(hj, "continuation", refuse)
    cfg = tmp_path / "load.toml"
    cfg.write_text('preset = "ch3-baseline"\n[model]\nTp = 0.3\n[solver]\nharmonics = 8\n')
    out = tmp_path / "out"
    assert main(["frf", str(cfg), "--out", str(out), "--omega-min", "0.3", "--omega-max", "1.5", "--quiet"]) == 0
    assert calls == [(0.3, 1.5)]
    rows = list(csv.reader(open(out / "branch.csv")))
    assert rows[0][:4] == ["omega", "mean", "rms", "stable"]
    assert len(rows) > 10 and float(rows[1][0]) == 0.3
    rec = json.loads((out / "run.json").read_text())
    for key in ("version", "model", "harmonics", "samples", "points", "compile_seconds", "solve_seconds", "result"):
        assert key in rec
    assert rec["model"]["Tp"] == 0.3 and rec["harmonics"] == 8 and rec["points"] == len(rows) - 1
    assert rec["derived"]["model.Tg"].startswith("eta * Tp")
    assert rec["compile_seconds"] >= rec["compile_wall_seconds"] >= 0 and rec["solve_seconds"] > 0
    assert isinstance(rec["compilation_cache"]["enabled"], bool) and rec["compilation_cache"]["message"]
    assert rec["bifurcations"] and all({"kind", "omega", "index"} <= set(p) for p in rec["bifurcations"])
    labelled = {r[7] for r in rows[1:]} - {""}
    assert labelled <= {"fold", "period-doubling", "neimark-sacker"} and labelled
    assert (out / "frf.png").stat().st_size > 10_000


def test_no_cache_turns_the_cache_off():
    from types import SimpleNamespace

    from hypoidjax.cli._common import compilation_cache

    status = compilation_cache(SimpleNamespace(no_cache=True))
    assert status["enabled"] is False and "path=False" in status["message"]


def test_frf_cli_refuses_bad_input_cleanly(tmp_path, capsys):
    assert main(["frf", "no-such-preset", "--out", str(tmp_path)]) == 2
    assert "neither a preset" in capsys.readouterr().err
    assert main(["frf", "ch3-baseline", "--out", str(tmp_path), "--samples", "4", "--harmonics", "8"]) == 2
    assert "n_samples" in capsys.readouterr().err
