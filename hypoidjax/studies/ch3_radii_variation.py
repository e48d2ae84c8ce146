"""Fig 3.4: effect of the directional rotation radii variation λ̃·2 ∈ {0.01, 0.1, 0.15, 0.18, 0.25}.

Text: growing λ̃·2 amplifies the second and third super-harmonic peaks (Ω ≈ 0.5, 0.33; none
visible at 0.01) and raises the peak value and frequency of the primary resonance.
"""

import pathlib

from ._families import variation_run


NAME = "ch3-radii-variation"
DESCRIPTION = "Fig 3.4: effect of the directional rotation radii variation λ̃·2 ∈ {0.01, 0.1, 0.15, 0.18, 0.25}"


VALUES = (0.01, 0.1, 0.15, 0.18, 0.25)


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
