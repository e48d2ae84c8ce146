"""Every chapter 3-4 study in --quick mode: summary keys and physically meaningful facts."""

import json

import pytest

from hypoidjax.studies import run_study


def _run(name, tmp_path):
    out = tmp_path / name
    s = run_study(name, out, quick=True)
    assert json.loads((out / "summary.json").read_text())["study"] == name
    assert list(out.glob("*.png")) and list(out.glob("*.csv"))
    return s


def test_ch3_validation(tmp_path):
    s = _run("ch3-validation", tmp_path)
    tp = s["turning_points"]
    assert len(tp) >= 2 and all(0.2 < w < 2.5 for w in tp)
    # Softening then hardening: the first fold is above the second (the curve veers left).
    assert tp[0] > tp[1]
    assert 0.2 < s["peak"]["omega"] < 2.5 and s["peak"]["rms"] > 1.0  # double-sided impact peak
    assert s["hbm_vs_ni"]["n"] >= 5 and s["hbm_vs_ni"]["median_rel_rms_error"] < 0.01


@pytest.mark.parametrize(
    "name,checks",
    [
        ("ch3-radii-variation", ["superharmonic_3_rises"]),
        ("ch3-stiffness-variation", ["primary_peak_omega_rises"]),
        ("ch3-radii-asymmetry", []),
        ("ch3-stiffness-asymmetry", ["only_double_sided_range_affected"]),
    ],
)
def test_ch3_families(tmp_path, name, checks):
    s = _run(name, tmp_path)
    assert len(s["cases"]) == 5
    for c in s["cases"].values():
        assert {"turning_points", "peak", "double_sided_omega"} <= set(c)
        assert c["peak"]["rms"] > 0
    for k in checks:  # claims of the text that our model reproduces even at R = 8
        assert s["checks"][k], (k, s["checks"])


def test_ch4_baseline(tmp_path):
    s = _run("ch4-baseline", tmp_path)
    assert set(s["classes"]) == {"0.45", "0.95", "1.18", "1.61", "1.75"}
    for c in s["classes"].values():
        assert {"period", "impact", "lyapunov"} <= set(c)
        assert c["impact"] in ("none", "single", "double")
        assert c["period"] == "aperiodic" or 1 <= c["period"] <= 12
    # Physically meaningful: the 0.45 motion is periodic with a negative exponent; 1.18 is chaotic
    # (positive exponent) on an unstable period-1 branch.
    assert s["classes"]["0.45"]["period"] == 1 and s["classes"]["0.45"]["lyapunov"] < 0
    assert s["classes"]["1.18"]["lyapunov"] > 0 and not any(s["hbm_stable_at"]["1.18"]["period1"])
    assert s["period2"], "no period-2 branch found"


@pytest.mark.parametrize("name", ["ch4-load", "ch4-te"])
def test_ch4_jumps(tmp_path, name):
    s = _run(name, tmp_path)
    assert set(s["jumps"]) == set(s["text_jumps"])
    for j in s["jumps"].values():
        assert j == sorted(j) and len(j) >= 1


def test_ch4_existence(tmp_path):
    s = _run("ch4-existence", tmp_path)
    for fam in ("load", "te"):
        f = s[fam]
        assert len(f["subharmonic_ranges"]) == len(s["values"]) == len(f["chaos_ranges"])
        # Every unstable range lies in the continuation range.
        assert all(0.19 <= a <= b <= 2.6 for rr in f["subharmonic_ranges"] for a, b in rr)
        # The light-load, large-TE baseline has a sub-harmonic range (period doubling at ~0.67).
        assert f["subharmonic_width"][0 if fam == "load" else -1] > 0.3
    assert s["checks"]["subharmonic_shrinks_with_load"]


def test_ch3_text_parameters_points_to_the_half_load_case(tmp_path):
    s = _run("ch3-text-parameters", tmp_path)
    best, base = s["best_match"], s["baseline"]
    assert (best["Tp"], best["e3"]) == (0.5, 0.5) and best["max_rel_error_vs_text"] < 0.01
    assert base["max_rel_error_vs_text"] > 0.2
    # Contact loss of the linear response is the first fold to within 0.06 in Ω.
    assert abs(base["linear_contact_loss"] - base["folds"][0]) < 0.06
