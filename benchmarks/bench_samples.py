"""Convergence of the baseline's folds and peak in the number of AFT samples n (R fixed).

The backlash force has a kinked derivative, so its DFT converges only algebraically in n;
this study picks the default samples per harmonic. Prints the located fold frequencies and
the located peak RMS for each n and their differences from the finest n.

    python benchmarks/bench_samples.py [--harmonics 16]
"""

import argparse

import numpy as np

import hypoidjax as hj


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--harmonics", type=int, default=16)
    args = ap.parse_args()
    r = args.harmonics
    pair = hj.preset("ch3-baseline")
    ns = [2**k for k in range(int(np.ceil(np.log2(2 * r + 1))), 12)]
    rows = []
    for n in ns:
        b = hj.continuation(pair, 0.3, 1.0, harmonics=r, samples=n, stability=False)
        tp = np.array(b.turning_points()[:4] + [np.nan] * max(0, 4 - len(b.turning_points())))
        rows.append((n, tp, float(b.peak().rms)))
    ref_tp, ref_peak = rows[-1][1], rows[-1][2]
    print(f"R = {r}; reference n = {rows[-1][0]}")
    print(f"{'n':>6} {'n/R':>6} {'folds':>40} {'max |Δfold|':>12} {'peak rms':>10} {'|Δpeak|/peak':>13}")
    for n, tp, peak in rows:
        print(
            f"{n:6d} {n / r:6.1f} {np.array2string(tp, precision=5):>40} "
            f"{np.nanmax(np.abs(tp - ref_tp)):12.2e} {peak:10.6f} {abs(peak - ref_peak) / ref_peak:13.2e}"
        )


if __name__ == "__main__":
    main()
