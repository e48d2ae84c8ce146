"""Fig 3.5: effect of the directional rotation radii asymmetry rp = rg ∈ {0.85, 0.95, 1.0, 1.05, 1.15}.

Text: the asymmetry only affects the response in the double-sided impact range; the primary
peak frequency increases with the coast/drive ratio.

The model reproduces the second claim but not the first: g switches at x̃ = 0 (eq 3.18b), so the
single-sided motions that enter the backlash change too. `max_reference_residual` measures it:
the residual of the symmetric (rp = rg = 1) equations at each asymmetric solution, by range of
x̃min (see `_families.XMIN_CLASSES`).
"""

import pathlib

from . import _common as bf
from ._families import asymmetry_run


NAME = "ch3-radii-asymmetry"
DESCRIPTION = "Fig 3.5: effect of the directional rotation radii asymmetry rp = rg ∈ {0.85, 0.95, 1.0, 1.05, 1.15}"


VALUES = (0.85, 0.95, 1.0, 1.05, 1.15)


def run(out: pathlib.Path, quick: bool = False) -> dict:
    names = [f"ch3-radii-asymmetry-{r}" for r in VALUES]
    labels = [f"rp = rg = {r}" for r in VALUES]
    _, facts, checks, worst = asymmetry_run(
        out, quick, names, labels, "Fig 3.5: radii asymmetry", "ch3-radii-asymmetry"
    )
    summary = dict(
        study="ch3-radii-asymmetry",
        quick=quick,
        cases=facts,
        checks=checks,
        max_reference_residual=worst,
        text="only the double-sided impact range is affected; peak frequency rises with rp = rg",
    )
    return bf.dump(out, summary)
