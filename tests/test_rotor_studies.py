"""The chapter 5 geared-rotor studies in quick mode: their numbers, not only their files."""

import json

import numpy as np
import pytest

from hypoidjax.io import read_csv
from hypoidjax.studies import ch5_backlash_bearing, ch5_mesh_bearing


@pytest.fixture(scope="module")
def mesh_bearing(tmp_path_factory):
    out = tmp_path_factory.mktemp("ch5mb")
    return out, ch5_mesh_bearing.run(out, quick=True)


@pytest.fixture(scope="module")
def backlash_bearing(tmp_path_factory):
    out = tmp_path_factory.mktemp("ch5bb")
    return out, ch5_backlash_bearing.run(out, quick=True)


@pytest.mark.slow
def test_mesh_bearing_quick(mesh_bearing):
    out, s = mesh_bearing
    assert json.loads((out / "summary.json").read_text())["study"] == "ch5-mesh-bearing"
    assert (out / "mesh_bearing.png").exists()
    assert s["branch_result"] == "successful" and s["ni_all_ok"]
    # HBM on the averaged bearings against NI on the same system (heavy load, no contact loss)
    assert s["max_relative_difference_hbm_ti_vs_ni_ti"]["mesh_force"] < 0.02
    # the mean mesh force balances the drive torque at every frequency; the dynamic part is a
    # fraction of it (no contact loss)
    rows = read_csv(out / "hbm_branch.csv")
    mean = np.array([float(r["mean_mesh_force_n"]) for r in rows])
    dyn = np.array([float(r["dynamic_mesh_force_n"]) for r in rows])
    assert np.all(np.abs(mean / mean[0] - 1) < 1e-3)
    assert 0 < s["peak_dynamic_mesh_force"]["n"] < mean[0]
    # the NI rows hold both bearing models at every NI frequency
    ni = read_csv(out / "ni_points.csv")
    assert sorted({r["bearings"] for r in ni}) == ["ti", "tv"]
    assert len(ni) == 2 * len(s["ni_points_hz"])
    assert all(isinstance(c["reproduced"], bool) for c in s["conclusions"].values())
    assert dyn.size == s["branch_points"]


@pytest.mark.slow
def test_backlash_bearing_quick(backlash_bearing):
    out, s = backlash_bearing
    assert (out / "backlash_bearing.png").exists()
    assert s["branch_result"] == "successful" and s["ni_all_ok"]
    lo, hi = s["jump_folds_hz"]
    assert lo < hi
    # softening jump: the sweep up jumps onto the resonant branch at the upper fold, the sweep
    # down falls off it at the lower fold, and the two sweeps differ in between
    assert s["softening"]
    assert s["sweep_up_jump"]["ratio"] > 1.4 and s["sweep_down_jump"]["ratio"] < 0.7
    assert s["sweep_hysteresis_ratio"] > 1.3
    half = 0.5 * (1.1 * hi - 0.9 * lo) / 8  # half the quick NI grid spacing
    assert abs(s["sweep_up_jump"]["hz"] - hi) <= half and abs(s["sweep_down_jump"]["hz"] - lo) <= half
    assert s["max_relative_tv_vs_ti_sweep_up"] < 0.05
    rows = read_csv(out / "ni_sweeps.csv")
    assert {r["sweep"] for r in rows} >= {"up_ti", "down_ti", "up_tv", "tv_no_backlash"}
