"""Fig 3.4: effect of the directional rotation radii variation λ̃·2 ∈ {0.01, 0.1, 0.15, 0.18, 0.25}.

Text: growing λ̃·2 amplifies the second and third super-harmonic peaks (Ω ≈ 0.5, 0.33; none
visible at 0.01) and raises the peak value and frequency of the primary resonance.
"""

import pathlib
import sys

import numpy as np


sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
import _branch_family as bf  # noqa: E402


VALUES = (0.01, 0.1, 0.15, 0.18, 0.25)


def superharmonic_peaks(branches):
    """RMS peaks of the lower (pre-fold) branch near Ω = 1/2 and 1/3."""
    out = []
    for b in branches:
        d = b.to_numpy()
        stop = int(np.argmax(np.diff(d["omega"]) < 0)) or len(d["omega"])
        low = {k: v[: stop + 1] for k, v in d.items()}
        out.append(dict(h2=bf.peak_near(low, 0.45, 0.56), h3=bf.peak_near(low, 0.30, 0.37)))
    return out


def increasing(x):
    x = np.asarray(x, float)
    return bool(np.all(np.diff(x) > 0))


def variation_run(out, quick, names, labels, title, study, text):
    branches, facts = bf.family(out, quick, names, labels, title)
    sh = superharmonic_peaks(branches)
    for n, s in zip(names, sh):
        facts[n]["superharmonic_rms"] = s
    peaks = [facts[n]["peak"] for n in names]
    checks = {
        "superharmonic_2_rises": increasing([s["h2"] for s in sh]),
        "superharmonic_3_rises": increasing([s["h3"] for s in sh]),
        "primary_peak_rises": increasing([p["rms"] for p in peaks]),
        "primary_peak_omega_rises": increasing([p["omega"] for p in peaks]),
    }
    return bf.dump(out, dict(study=study, quick=quick, cases=facts, checks=checks, text=text))


def run(out: pathlib.Path, quick: bool = False) -> dict:
    names = [f"ch3-radii-variation-{v}" for v in VALUES]
    return variation_run(
        out,
        quick,
        names,
        [f"λ̃·2 = {v}" for v in VALUES],
        "Fig 3.4: radii variation",
        "ch3-radii-variation",
        "super-harmonic peaks at 0.5 and 0.33 grow with λ̃·2; primary peak value and frequency rise",
    )


if __name__ == "__main__":
    bf.main(run)
