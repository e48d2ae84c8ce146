"""Figs 4.10-4.11: period-2 HBM branches and NI sweep-up bifurcation diagrams for |ẽ3| = 0.225, 0.115.

Text (|ẽ3| = 0.225): period 1 → single-sided period 2 at 0.99 → chaos at 1.21 → single-sided
period 2 at 1.84 → period 1 at 1.94. |ẽ3| = 0.115: period 1 → double-sided → period 1.
"""

import pathlib

from ._families import jumps_study


NAME = "ch4-te"
DESCRIPTION = "Figs 4.10-4.11: period-2 HBM branches and NI sweep-up bifurcation diagrams for |ẽ3| = 0.225, 0.115"


TEXT_JUMPS = {"ch4-te-0.225": [0.99, 1.21, 1.84, 1.94], "ch4-te-0.115": None}


def run(out: pathlib.Path, quick: bool = False) -> dict:
    return jumps_study(out, quick, list(TEXT_JUMPS), TEXT_JUMPS, "ch4-te", "Figs 4.10: static TE |ẽ3| = 0.225, 0.115")
