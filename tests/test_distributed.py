"""Sharded and multi-process sweeps give the single-device results.

Each check runs in a subprocess so that the device count and `jax.distributed` state of the
main test process are untouched.
"""

import os
import socket
import subprocess
import sys
import textwrap

import numpy as np
import pytest


SWEEP = textwrap.dedent(
    """
    import sys, numpy as np, jax
    jax.config.update("jax_num_cpu_devices", {local})
    {init}
    import hypoidjax as hj
    from hypoidjax._workflows import batch as B, distributed as D
    p = hj.preset("ch3-baseline")
    grid = np.column_stack([np.linspace(0.03, 0.06, 5), np.full(5, 0.1)])
    st = B.parameter_grid(p, lambda s: (s.zeta, s.Tp), grid)
    hb = hj.HarmonicBalance(4)
    out = D.sharded_vmap(lambda s: hj.solve_hbm(s, 1.5, hb), st)
    ref = B.batched_solve_hbm(st, 1.5, hb)
    err = float(np.max(np.abs(np.asarray(out.coeffs) - np.asarray(ref.coeffs))))
    print("RESULT", jax.process_index(), jax.device_count(), out.coeffs.shape[0], err, bool(np.all(out.converged)))
    """
)


def _run(code, env_extra=None, timeout=600):
    env = {**os.environ, **(env_extra or {})}
    return subprocess.Popen(
        [sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env
    )


def _result(proc, timeout=600):
    out, err = proc.communicate(timeout=timeout)
    assert proc.returncode == 0, err[-3000:]
    line = [ln for ln in out.splitlines() if ln.startswith("RESULT")][-1].split()
    return int(line[1]), int(line[2]), int(line[3]), float(line[4]), line[5] == "True"


@pytest.mark.slow
def test_sharded_over_two_local_devices():
    proc, devices, size, err, ok = _result(_run(SWEEP.format(local=2, init="")))
    assert (devices, size, ok) == (2, 5, True)  # 5 members over 2 devices: padded, then trimmed
    assert err < 1e-12


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.slow
def test_two_processes_on_localhost():
    port = _free_port()
    procs = []
    for rank in range(2):
        init = (
            "from hypoidjax._workflows.distributed import initialise_distributed\n"
            f"initialise_distributed('127.0.0.1:{port}', 2, {rank})"
        )
        procs.append(_run(SWEEP.format(local=1, init=init)))
    results = [_result(p) for p in procs]
    assert sorted(r[0] for r in results) == [0, 1]
    for _, devices, size, err, ok in results:
        assert (devices, size, ok) == (2, 5, True)
        assert err < 1e-12
    np.testing.assert_equal(len(results), 2)
