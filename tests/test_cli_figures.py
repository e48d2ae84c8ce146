"""Figures: every series in the legend, units on the axes, the global matplotlib backend untouched."""

from types import SimpleNamespace

import matplotlib
import numpy as np
import pytest

from hypoidjax.plotting import analysis, branches, frf


def _labels(ax) -> list[str]:
    legend = ax.get_legend()
    assert legend is not None
    return [t.get_text() for t in legend.get_texts()]


class FakeBranch:
    """A branch of 5 points, stable - unstable - stable, with a fold located between each change."""

    omega = np.array([0.3, 0.4, 0.5, 0.45, 0.6])
    rms = np.array([0.1, 0.3, 0.6, 0.5, 0.7])

    def __init__(self):
        self.stable = np.array([True, True, False, True, True])
        self.located = [
            SimpleNamespace(kind="fold", index=2, omega=0.47, rms=0.45, mean=1.0),
            SimpleNamespace(kind="period-doubling", index=3, omega=0.48, rms=0.55, mean=1.0),
        ]

    def to_numpy(self):
        return {"omega": self.omega, "rms": self.rms, "mean": self.rms + 1, "stable": self.stable}

    def bifurcations(self):
        return self.located

    def segments(self):
        a, b = self.located
        seg = lambda st, w, r: SimpleNamespace(stable=st, omega=np.array(w), rms=np.array(r), mean=np.array(r) + 1)
        return [
            seg(True, [0.3, 0.4, a.omega], [0.1, 0.3, a.rms]),
            seg(False, [a.omega, 0.5, b.omega], [a.rms, 0.6, b.rms]),
            seg(True, [b.omega, 0.45, 0.6], [b.rms, 0.5, 0.7]),
        ]


@pytest.fixture
def svg_backend():
    """Run with a non-default backend: a helper that switches to Agg globally is caught."""
    before = matplotlib.get_backend()
    matplotlib.use("svg", force=True)
    yield
    assert matplotlib.get_backend() == "svg"
    matplotlib.use(before, force=True)


def test_branch_pieces_end_at_located_points_and_markers_are_labelled(tmp_path, svg_backend):
    b = FakeBranch()
    pieces = frf.branch_pieces(b, "rms")
    assert [p[2] for p in pieces] == [True, False, True]
    assert pieces[0][0][-1] == pieces[1][0][0] == 0.47  # the unstable piece starts at the located fold
    fig, axes = branches.figure(1, 1)
    ax = axes[0, 0]
    branches.branch_axes(ax, [b], labels=["period 1"])
    branches.ni_points(ax, [0.3, 0.4], [0.1, 0.3], "NI sweep up")
    branches.ni_points(ax, [0.4, 0.3], [0.3, 0.1], "NI sweep down", color="C3")
    branches.reference_band(ax, 0.42, 0.44, "text: jump-up range")
    labels = _labels(ax)
    for want in ("period 1", "fold (turning point)", "period-doubling", "stable (Floquet |μ| < 1)", "unstable"):
        assert want in labels
    assert {"NI sweep up", "NI sweep down", "text: jump-up range"} <= set(labels)
    markers = {ln.get_label(): ln.get_marker() for ln in ax.get_lines()}
    assert markers["NI sweep up"] == "o" and markers["NI sweep down"] == "s"
    assert "Ω" in ax.get_xlabel() and "x̃" in ax.get_ylabel()
    branches.save(fig, tmp_path / "b.png")
    assert (tmp_path / "b.png").stat().st_size > 1000


def test_frf_figure_with_scales_has_hz_and_um_axes(tmp_path, svg_backend):
    scales = SimpleNamespace(omega_n=4893.0, backlash=20e-6, omega_to_hz=lambda w: w * 4893.0 / (2 * np.pi))
    frf.frf_figure(FakeBranch(), tmp_path / "frf.png", title="t", scales=scales)
    assert (tmp_path / "frf.png").stat().st_size > 10_000


def test_time_domain_figures_label_every_series(tmp_path, svg_backend):
    n, spp = 64, 16
    t = np.linspace(0, 8 * np.pi, n, endpoint=False)
    state = SimpleNamespace(y=np.column_stack([np.cos(t), -np.sin(t)]), omega=1.0)
    state.strobe = state.y[::spp]
    ax = analysis.plot_poincare(state)
    assert any("phase 0" in s for s in _labels(ax)) and any("backlash" in s for s in _labels(ax))
    ax = analysis.plot_phase_plane(state)
    assert "steady-state trajectory" in _labels(ax)
    ax = analysis.plot_spectrum(np.arange(1, 9) * 1.0, np.ones(8), 1.0, nu=2)
    assert "multiples of Ω/2" in _labels(ax) and "amplitude" in ax.get_ylabel()
    for direction, marker in (("up", "o"), ("down", "s")):
        res = SimpleNamespace(
            omega=np.array([0.4, 0.5, 0.6]),
            rms=np.array([0.1, 0.2, 0.3]),
            ok=np.array([True, False, True]),
            poincare=np.zeros((3, 4, 2)),
        )
        ax = analysis.plot_sweep(res, direction=direction)
        labels = _labels(ax)
        assert f"RMS, NI sweep {direction}" in labels and "integration failed" in labels
        assert any("Poincaré" in s for s in labels)
        assert ax.get_lines()[0].get_marker() == marker
    analysis.sweep_figure(res, tmp_path / "s.png", direction="down")
    assert (tmp_path / "s.png").stat().st_size > 1000


def test_existence_ranges_legend(svg_backend):
    ax = analysis.new_axes()
    branches.ranges_axes(ax, [0.1, 0.2], [[(0.5, 0.6)], [(0.55, 0.7)]], label="period 2")
    assert _labels(ax) == ["period 2", "range start", "range end"]
