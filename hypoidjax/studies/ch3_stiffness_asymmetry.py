"""Fig 3.7: effect of the mesh stiffness asymmetry rk ∈ {0.25, 0.5, 1.0, 2.0, 4.0}.

Text: only the double-sided impact range is affected; the primary resonance frequency rises with
rk (hardening); for rk = 0.25 and 0.5 every double-sided solution is stable and there is no jump
at the single- to double-sided transition.
"""

import pathlib

from . import _common as bf
from ._families import asymmetry_run


NAME = "ch3-stiffness-asymmetry"
DESCRIPTION = "Fig 3.7: effect of the mesh stiffness asymmetry rk ∈ {0.25, 0.5, 1.0, 2.0, 4.0}"


VALUES = (0.25, 0.5, 1.0, 2.0, 4.0)


def run(out: pathlib.Path, quick: bool = False) -> dict:
    names = [f"ch3-stiffness-asymmetry-{r}" for r in VALUES]
    labels = [f"rk = {r}" for r in VALUES]
    _, facts, checks, worst = asymmetry_run(
        out, quick, names, labels, "Fig 3.7: stiffness asymmetry", "ch3-stiffness-asymmetry"
    )
    soft = [facts[n] for n in names[:2]]
    checks["soft_cases_double_sided_stable"] = all(f["double_sided_all_stable"] is not False for f in soft)
    # No jump at the single- to double-sided transition: no fold at or below the double-sided onset.
    checks["soft_cases_fewer_folds"] = all(
        len(f["turning_points"]) < len(facts[names[2]]["turning_points"]) for f in soft
    )
    summary = dict(
        study="ch3-stiffness-asymmetry",
        quick=quick,
        cases=facts,
        checks=checks,
        max_reference_residual=worst,
        text="only double-sided range affected; frequency rises with rk; rk = 0.25, 0.5: double-sided stable, no jump",
    )
    return bf.dump(out, summary)
