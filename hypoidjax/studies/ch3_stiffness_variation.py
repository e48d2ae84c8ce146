"""Fig 3.6: effect of the mesh stiffness variation (k̃2, k̃3) = m (-0.0405, 0.0294), m ∈ {1, 2, 4, 6, 8}.

Text: larger stiffness variation amplifies the super-harmonic peaks and raises both the
frequency and the peak value of the primary resonance.
"""

import pathlib

from ._families import variation_run


NAME = "ch3-stiffness-variation"
DESCRIPTION = "Fig 3.6: effect of the mesh stiffness variation (k̃2, k̃3) = m (-0.0405, 0.0294), m ∈ {1, 2, 4, 6, 8}"


VALUES = (1, 2, 4, 6, 8)


def run(out: pathlib.Path, quick: bool = False) -> dict:
    names = [f"ch3-stiffness-variation-{m}" for m in VALUES]
    labels = [f"(k̃2, k̃3) = ({-0.0405 * m:.4g}, {0.0294 * m:.4g})" for m in VALUES]
    return variation_run(
        out,
        quick,
        names,
        labels,
        "Fig 3.6: mesh stiffness variation",
        "ch3-stiffness-variation",
        "super-harmonic peaks amplified; primary resonance frequency and peak value rise",
    )
