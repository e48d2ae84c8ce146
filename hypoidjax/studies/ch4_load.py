"""Figs 4.8-4.9: period-2 HBM branches and NI sweep-up bifurcation diagrams for T̃p = 0.3 and 0.5.

Text (T̃p = 0.3): period 1 → single-sided period 2 at 1.22 → double-sided at 1.42 → period
doubling to chaos from 1.48 → single-sided period 2 at 1.88 → period 1 at about 2.0.
T̃p = 0.5: period 1 → double-sided period 2 → single-sided → period 1 (no numbers given).
"""

import pathlib

from ._families import jumps_study


NAME = "ch4-load"
DESCRIPTION = "Figs 4.8-4.9: period-2 HBM branches and NI sweep-up bifurcation diagrams for T̃p = 0.3 and 0.5"


TEXT_JUMPS = {"ch4-load-0.3": [1.22, 1.42, 1.48, 1.88, 2.0], "ch4-load-0.5": None}


def run(out: pathlib.Path, quick: bool = False) -> dict:
    names = list(TEXT_JUMPS)
    return jumps_study(out, quick, names, TEXT_JUMPS, "ch4-load", "Figs 4.8: static load T̃p = 0.3, 0.5")
