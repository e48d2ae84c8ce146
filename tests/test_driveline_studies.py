"""Quick runs of the chapter 6-7 driveline studies with numeric checks of their physics."""

import json

import numpy as np
import pytest

import hypoidjax as hj
from hypoidjax.studies import ch6_external_excitation, ch6_housing_coupling, ch7_propshaft_coupling


def _csv(path):
    return np.genfromtxt(path, delimiter=",", names=True, dtype=None, encoding="utf-8")


@pytest.mark.slow
def test_ch6_housing_coupling_quick(tmp_path):
    s = ch6_housing_coupling.run(tmp_path, quick=True)
    assert s["facts"]["all_converged"]
    assert json.loads((tmp_path / "summary.json").read_text())["name"] == "ch6-housing-coupling"
    for f in ("table_6_2.csv", "identified.csv", "fig_6_9_6_10.png", "fig_6_11_6_12.png"):
        assert (tmp_path / f).stat().st_size > 0
    # the housing changes the mesh force; the rigid-housing peak sits at a rotor natural frequency
    assert s["facts"]["full_vs_none_max_rel"] > 0.1
    modes = hj.linear_modes(hj.table_6_1_rotor())[0]
    assert np.min(np.abs(modes - s["facts"]["peak_no_coupling"]["hz"])) <= 40.0
    d = _csv(tmp_path / "table_6_2.csv")
    acc = d["acceleration_ms2"][d["case"] == "full coupling"]
    assert np.all(np.isfinite(acc)) and np.all(acc > 0)
    assert len(s["text_conclusions"]) == 5


@pytest.mark.slow
def test_ch6_external_excitation_quick(tmp_path):
    s = ch6_external_excitation.run(tmp_path, quick=True)
    assert s["all_converged"]
    lines = s["line_360hz_at_300hz_n"]
    # the 360 Hz line exists only with the external force
    assert lines["point1"] > 1.0 and lines["point2"] > 1.0
    assert lines["no external excitation"] < 1e-6 * lines["point1"]
    # the mesh-frequency line barely moves (the mesh stays in contact: near superposition)
    m = s["mesh_line_300hz_n"]
    for k in ("point1", "point2"):
        assert abs(m[k] / m["no external excitation"] - 1) < 0.05
    assert (tmp_path / "spectrum_300hz.csv").stat().st_size > 0


@pytest.mark.slow
def test_ch7_propshaft_coupling_quick(tmp_path):
    s = ch7_propshaft_coupling.run(tmp_path, quick=True)
    assert s["all_converged"]
    assert 550.0 < s["mode_near_625_hz"] < 700.0
    rel = s["max_relative_change"]
    assert rel["L=0.1"] > 0.0
    # more shaft damping never raises the peak near the mode
    near = s["peak_near_mode_n"]
    assert near["zeta 0.08"] <= near["zeta 0.005"] * (1 + 1e-6)
    d = _csv(tmp_path / "branches.csv")
    assert set(np.unique(d["case"])) >= {"rigid", "L=0.1", "L=0.15"}
