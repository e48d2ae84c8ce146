"""Sweeps: hysteresis between sweeps up and down (Duffing and the baseline gear pair, Figs
3.3/4.2), chunked = unchunked, batched bifurcation diagrams, sharding over 2 CPU devices."""

import os
import subprocess
import sys
import textwrap

import jax.numpy as jnp
import numpy as np
import pytest

import hypoidjax as hj


KW = dict(n_transient=150, n_record=12, samples_per_period=32, rtol=1e-9, atol=1e-9)


def test_duffing_hysteresis_up_down():
    d = hj.Duffing()  # hardening: the resonance bends right, jump down near Ω ≈ 1.45
    grid = hj.frequency_grid(0.8, 1.8, 0.1, "up")
    # No backlash in a Duffing oscillator: a threshold it never reaches makes every point
    # "none", so the class changes only with the period.
    up = hj.sequential_sweep(d, grid, **KW, half_backlash=10.0)
    down = hj.sequential_sweep(d, grid[::-1], **KW, half_backlash=10.0)
    ru, rd = np.asarray(up.rms), np.asarray(down.rms)[::-1]
    assert bool(np.all(up.ok)) and bool(np.all(down.ok))
    band = np.isclose(grid, 1.2)
    assert ru[band][0] > 3 * rd[band][0]  # up stays on the large branch
    np.testing.assert_allclose(ru[~band], rd[~band], rtol=1e-6)  # one solution elsewhere
    assert hj.class_changes(up) == []  # period-1, no-impact class throughout
    assert np.all(np.asarray(up.period) == 1) and np.all(np.asarray(up.impact) == 0)


def test_gear_pair_hysteresis_up_down():
    pair = hj.preset("ch3-baseline")
    grid = np.array([0.4, 0.5, 0.6, 0.7, 0.8])
    up = hj.sequential_sweep(pair, grid, **KW)
    down = hj.sequential_sweep(pair, grid[::-1], **KW)
    ru, rd = np.asarray(up.rms), np.asarray(down.rms)[::-1]
    print("up", ru, "\ndown", rd)
    # Below the jumps: one linear no-impact solution.
    assert ru[0] == pytest.approx(rd[0], rel=1e-6) and int(up.impact[0]) == 0
    # Sweep up stays on the large period-1 branch past the fold (text: the branch turns
    # back at Ω ≈ 0.8064); sweep down is on the small-amplitude motions.
    assert ru[3] > 1.5 * rd[3] and ru[4] > 1.5 * rd[4]
    assert int(up.period[3]) == 1 and int(up.impact[3]) == 2


def test_chunked_sweep_equals_single_scan():
    d = hj.Duffing()
    grid = np.array([0.9, 1.0, 1.1, 1.2, 1.3])
    calls = []
    whole = hj.sequential_sweep(d, grid, **KW)
    chunked = hj.sequential_sweep(d, grid, **KW, chunk_size=2, callback=lambda i, n: calls.append((i, n)))
    assert calls == [(2, 5), (4, 5), (5, 5)]
    np.testing.assert_allclose(np.asarray(chunked.rms), np.asarray(whole.rms), rtol=1e-12)
    assert chunked.poincare.shape == (5, 12, 2)
    rows = whole.rows()
    assert list(rows[0]) == ["omega", "mean", "rms", "xmax", "xmin", "period", "impact", "ok"]


def test_bifurcation_diagram_shapes_and_consistency():
    d = hj.Duffing()
    omegas = jnp.array([0.9, 1.2])
    y0s = jnp.array([[0.0, 0.0], [3.0, 0.0]])
    bd = hj.bifurcation_diagram(d, omegas, y0s, **KW)
    assert bd.rms.shape == (2, 2) and bd.poincare.shape == (2, 2, 12, 2)
    rms = np.asarray(bd.rms)
    assert rms[0, 0] == pytest.approx(rms[0, 1], rel=1e-6)  # one solution below the band
    assert rms[1, 1] > 3 * rms[1, 0]  # two coexisting period-1 solutions in it
    assert np.all(np.asarray(bd.period) == 1)


def test_bad_sweep_inputs():
    with pytest.raises(ValueError, match="direction"):
        hj.frequency_grid(0.5, 1.0, 0.1, "sideways")
    with pytest.raises(ValueError, match="omega_max"):
        hj.frequency_grid(1.0, 0.5, 0.1)
    with pytest.raises(ValueError, match="dof"):
        hj.sequential_sweep(hj.Duffing(), [1.0], dof=1)
    with pytest.raises(ValueError, match="y0s"):
        hj.bifurcation_diagram(hj.Duffing(), [1.0], jnp.zeros((2, 3)))
    np.testing.assert_allclose(hj.frequency_grid(0.5, 1.0, 0.25, "down"), [1.0, 0.75, 0.5])


SHARDED = textwrap.dedent(
    """
    import jax, jax.numpy as jnp, numpy as np
    import hypoidjax as hj
    assert len(jax.devices()) == 2, jax.devices()
    sys_ = hj.LinearSystem(M=[[1.0]], C=[[0.2]], K=[[1.0]], f_cos=[1.0], f_sin=[0.0], f_mean=[0.0])
    om = jnp.array([0.5, 0.8, 1.1])  # 3 points: padded to 4 over 2 devices
    kw = dict(n_transient=40, n_record=2, samples_per_period=8)
    a = hj.bifurcation_diagram(sys_, om, jnp.zeros((1, 2)), devices=jax.devices(), **kw)
    b = hj.bifurcation_diagram(sys_, om, jnp.zeros((1, 2)), **kw)
    np.testing.assert_allclose(np.asarray(a.rms), np.asarray(b.rms), rtol=1e-12)
    exact = np.abs(np.asarray([sys_.receptance(w)[0] for w in om])) / np.sqrt(2)
    np.testing.assert_allclose(np.asarray(a.rms[:, 0]), exact, rtol=1e-6)
    print("OK")
    """
)


def test_sharded_bifurcation_diagram_on_two_cpu_devices():
    env = {**os.environ, "XLA_FLAGS": "--xla_force_host_platform_device_count=2", "JAX_PLATFORMS": "cpu"}
    out = subprocess.run([sys.executable, "-c", SHARDED], env=env, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    assert "OK" in out.stdout
