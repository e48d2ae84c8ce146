"""The studies: the registry, every chapter 3-4 study in --quick mode against the text's numbers
and the stated conclusions, and the stored full-run summaries behind studies/README.md."""

import json
import pathlib

import numpy as np
import pytest

from hypoidjax.studies import STUDIES, get_study, run_study, study_names


RESULTS = pathlib.Path(__file__).resolve().parents[1] / "studies" / "results"


def _run(name, tmp_path):
    out = tmp_path / name
    s = run_study(name, out, quick=True)
    assert json.loads((out / "summary.json").read_text())["study"] == name
    assert list(out.glob("*.png")) and list(out.glob("*.csv"))
    return s


def _full(name) -> dict:
    return json.loads((RESULTS / name / "summary.json").read_text())


def test_registry():
    names = study_names()
    assert len(names) == len(set(names)) == len(STUDIES)
    for s in STUDIES:
        assert s.NAME.replace("-", "_") == s.__name__.rsplit(".", 1)[-1]
        assert s.DESCRIPTION and "\n" not in s.DESCRIPTION and callable(s.run)
        assert get_study(s.NAME) is s
    with pytest.raises(ValueError, match="unknown study 'ch9-nothing'; expected one of: ch3-validation"):
        get_study("ch9-nothing")
    # Every stored full-run summary belongs to a registered study and says which one.
    stored = [p.name for p in RESULTS.iterdir() if (p / "summary.json").exists()]
    assert set(stored) <= set(names), sorted(set(stored) - set(names))
    for name in stored:
        assert _full(name).get("study", name) == name


@pytest.mark.slow
def test_ch3_validation(tmp_path):
    s = _run("ch3-validation", tmp_path)
    tp = s["turning_points"]
    assert len(tp) >= 2 and all(0.2 < w < 2.5 for w in tp)
    # Softening then hardening: the first fold is above the second (the curve veers left).
    assert tp[0] > tp[1]
    assert 0.2 < s["peak"]["omega"] < 2.5 and s["peak"]["rms"] > 1.0  # double-sided impact peak
    assert s["hbm_vs_ni"]["n"] >= 5 and s["hbm_vs_ni"]["median_rel_rms_error"] < 0.01


@pytest.mark.slow
@pytest.mark.parametrize(
    "name,checks",
    [("ch3-radii-variation", ["superharmonic_3_rises"]), ("ch3-stiffness-variation", ["primary_peak_omega_rises"])],
)
def test_ch3_variation_families(tmp_path, name, checks):
    s = _run(name, tmp_path)
    assert len(s["cases"]) == 5
    for c in s["cases"].values():
        assert {"turning_points", "peak", "double_sided_omega"} <= set(c)
        assert c["peak"]["rms"] > 0
    for k in checks:  # claims of the text that our model reproduces even at R = 8
        assert s["checks"][k], (k, s["checks"])


def _peak_omegas(s):
    return np.array([c["peak"]["omega"] for c in s["cases"].values()])


@pytest.mark.slow
def test_ch3_radii_asymmetry_conclusions(tmp_path):
    """Fig 3.5. Text: only the double-sided range is affected; the peak frequency rises with rp = rg.

    In the model (g switches at x̃ = 0, eq 3.18b) single-sided motions that enter the backlash
    change too: the first claim is false, the second holds.
    """
    s = _run("ch3-radii-asymmetry", tmp_path)
    r = s["max_reference_residual"]  # largest symmetric-model residual of the rp = rg != 1 solutions
    assert r["outside_backlash"] < 1e-6  # x̃ > 0 throughout: identical to the symmetric case
    assert r["inside_backlash"] > 1e-3  # -1 < x̃min < 0: different (measured 7.8e-3)
    assert r["coast_contact"] > 1e-2
    assert not s["checks"]["only_double_sided_range_affected"]
    assert np.all(np.diff(_peak_omegas(s)) > 0.01)  # 0.779 ... 0.870 at R = 8
    first_folds = [c["turning_points"][0] for c in s["cases"].values()]
    assert np.ptp(first_folds) < 1e-4  # contact loss (x̃ = 1) does not see the asymmetry


@pytest.mark.slow
def test_ch3_stiffness_asymmetry_conclusions(tmp_path):
    """Fig 3.7. Text: only the double-sided range is affected (holds: k acts only beyond x̃ = -1);
    the peak frequency rises with rk (holds); rk = 0.25, 0.5 have stable double-sided solutions
    and no jump (false: both have unstable double-sided solutions and rk = 0.5 keeps its fold pair)."""
    s = _run("ch3-stiffness-asymmetry", tmp_path)
    r = s["max_reference_residual"]
    assert r["outside_backlash"] < 1e-8 and r["inside_backlash"] < 1e-8 and r["coast_contact"] > 1e-2
    assert s["checks"]["only_double_sided_range_affected"]
    assert np.all(np.diff(_peak_omegas(s)) > 0.05)
    cases = list(s["cases"].values())
    assert [c["double_sided_all_stable"] for c in cases[:2]] == [False, False]
    assert len(cases[0]["turning_points"]) == 2 and len(cases[1]["turning_points"]) == len(cases[2]["turning_points"])


@pytest.mark.slow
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


def _assert_jumps_match(summary, tol):
    for case, text in summary["text_jumps"].items():
        ours = np.asarray(summary["jumps"][case])
        if text is None:  # the text: period 1 and 2 only, no numbers
            assert not summary["cases"][case]["aperiodic_motion"], case
            continue
        assert summary["cases"][case]["aperiodic_motion"], case
        for t in text:
            assert np.min(np.abs(ours - t)) <= tol, (case, t, ours.tolist())


@pytest.mark.slow
@pytest.mark.parametrize("name", ["ch4-load", "ch4-te"])
def test_ch4_jumps_match_the_text(tmp_path, name):
    """Each jump the text gives (Figs 4.8-4.11) has a class change of our NI sweep up within half
    the quick step (0.05) plus 0.025; the cases without numbers show no chaos, as the text says."""
    s = _run(name, tmp_path)
    assert s["jump_tolerance"] == pytest.approx(0.05)
    _assert_jumps_match(s, 0.05)


@pytest.mark.slow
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


@pytest.mark.slow
def test_ch3_text_parameters_points_to_the_half_load_case(tmp_path):
    s = _run("ch3-text-parameters", tmp_path)
    best, base = s["best_match"], s["baseline"]
    assert (best["Tp"], best["e3"]) == (0.5, 0.5) and best["max_rel_error_vs_text"] < 0.01
    assert base["max_rel_error_vs_text"] > 0.2
    # Contact loss of the linear response is the first fold to within 0.06 in Ω.
    assert abs(base["linear_contact_loss"] - base["folds"][0]) < 0.06


def test_full_run_jumps_match_the_text():
    """The stored full runs (ΔΩ = 0.01) behind studies/README.md: every text jump within 0.03."""
    for name in ("ch4-load", "ch4-te"):
        s = _full(name)
        assert not s["quick"]
        for case, text in s["text_jumps"].items():
            for t in text or ():
                assert np.min(np.abs(np.asarray(s["jumps"][case]) - t)) <= 0.03, (name, case, t)


def test_full_run_asymmetry_conclusions():
    """The stored full runs (R = 16) support what studies/README.md says about Figs 3.5 and 3.7."""
    radii, stiff = _full("ch3-radii-asymmetry"), _full("ch3-stiffness-asymmetry")
    assert not radii["quick"] and not stiff["quick"]
    for s in (radii, stiff):
        assert s["checks"]["branches_complete"] and s["checks"]["primary_peak_omega_rises"]
    assert not radii["checks"]["only_double_sided_range_affected"]
    assert radii["max_reference_residual"]["outside_backlash"] < 1e-6
    assert radii["max_reference_residual"]["inside_backlash"] > 1e-3
    assert stiff["checks"]["only_double_sided_range_affected"]
    assert not stiff["checks"]["soft_cases_double_sided_stable"]
