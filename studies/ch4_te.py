"""Figs 4.10-4.11: period-2 HBM branches and NI sweep-up bifurcation diagrams for |ẽ3| = 0.225, 0.115.

Text (|ẽ3| = 0.225): period 1 → single-sided period 2 at 0.99 → chaos at 1.21 → single-sided
period 2 at 1.84 → period 1 at 1.94. |ẽ3| = 0.115: period 1 → double-sided → period 1.
"""

import pathlib
import sys


sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
import _branch_family as bf  # noqa: E402
from ch4_load import jumps_study  # noqa: E402


TEXT_JUMPS = {"ch4-te-0.225": [0.99, 1.21, 1.84, 1.94], "ch4-te-0.115": None}


def run(out: pathlib.Path, quick: bool = False) -> dict:
    return jumps_study(out, quick, list(TEXT_JUMPS), TEXT_JUMPS, "ch4-te", "Figs 4.10: static TE |ẽ3| = 0.225, 0.115")


if __name__ == "__main__":
    bf.main(run)
