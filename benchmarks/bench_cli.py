"""Whole-process wall time of ``hypoidjax frf ch3-baseline``: cold (empty cache), repeated, and the import floor.

Each run is a fresh process with its own cache folder (``HYPOIDJAX_CACHE_DIR``): the first
pays tracing and compilation, later ones read the stored executables back. Alternating runs
with ``HYPOIDJAX_FULL_EXIT=1`` measure the interpreter teardown the command skips. The floor
is ``python -c "import hypoidjax"`` plus the matplotlib modules the command draws with (its
figure and Agg canvas, not pyplot), measured in the same run; the load average is printed
beside them (this machine is shared: compare the ratios).

    python benchmarks/bench_cli.py [--repeats 3]
"""

import argparse
import os
import subprocess
import sys
import tempfile
import time


def wall(cmd, env) -> float:
    t0 = time.perf_counter()
    subprocess.run(cmd, env=env, check=True, capture_output=True)
    return time.perf_counter() - t0


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        cache = os.path.join(tmp, "cache")
        env = {**os.environ, "HYPOIDJAX_CACHE_DIR": cache, "HYPOIDJAX_NO_CACHE": "", "MPLBACKEND": "Agg"}
        frf = [sys.executable, "-m", "hypoidjax", "frf", "ch3-baseline", "--out", os.path.join(tmp, "out"), "--quiet"]
        runs = [wall(frf, env) for _ in range(1 + args.repeats)]
        # the interpreter teardown the command skips, measured by alternating runs
        full_env = {**env, "HYPOIDJAX_FULL_EXIT": "1"}
        pairs = [(wall(frf, env), wall(frf, full_env)) for _ in range(args.repeats)]
        mpl = "import hypoidjax, matplotlib.figure, matplotlib.backends.backend_agg"
        floor = min(wall([sys.executable, "-c", mpl], env) for _ in range(2))
    print(f"load average {os.getloadavg()[0]:.1f}")
    print(f"hypoidjax frf ch3-baseline: cold {runs[0]:.2f} s, repeated {', '.join(f'{r:.2f}' for r in runs[1:])} s")
    print(f"import floor (hypoidjax + matplotlib): {floor:.2f} s")
    print(
        "prompt exit vs full teardown (alternating): "
        + ", ".join(f"{a:.2f}/{b:.2f}" for a, b in pairs)
        + f" s; mean saving {sum(b - a for a, b in pairs) / len(pairs):.2f} s"
    )
    best = min(runs[1:])
    print(f"repeated / cold: {best / runs[0]:.2f}; repeated - import floor: {best - floor:.2f} s")
    print(f"target: repeated <= 2.5 s (best {best:.2f} s)")


if __name__ == "__main__":
    main()
