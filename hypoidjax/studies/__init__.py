"""The dissertation studies: one module per figure or figure group, registered in `STUDIES`.

Every study module exposes `NAME` (the CLI name, e.g. ``"ch3-validation"``), `DESCRIPTION` (one
line) and ``run(out: pathlib.Path, quick: bool) -> dict``, which writes its figures, CSV data
and ``summary.json`` under `out` and returns the summary. ``quick=True`` is the coarse form the
test suite runs (seconds to a few minutes); the full runs give the numbers in
``studies/README.md`` and ``studies/results/NAME/summary.json``.

    hypoidjax study NAME --out DIR [--quick]
"""

from types import ModuleType

from ..io import prepare_output_dir, write_json
from . import (
    ch3_radii_asymmetry,
    ch3_radii_variation,
    ch3_stiffness_asymmetry,
    ch3_stiffness_variation,
    ch3_switch_points,
    ch3_text_parameters,
    ch3_validation,
    ch4_baseline,
    ch4_existence,
    ch4_load,
    ch4_te,
    ch5_backlash_bearing,
    ch5_bearing_stiffness,
    ch5_mesh_bearing,
    ch5_support_stiffness,
    ch6_external_excitation,
    ch6_housing_coupling,
    ch6_housing_identification,
    ch7_propshaft_coupling,
    ch7_propshaft_modes,
    design_damping,
    design_rotor,
    sensitivity_ch3,
    sensitivity_rotor,
)


#: Every study module, in chapter order.
STUDIES: tuple[ModuleType, ...] = (
    ch3_validation,
    ch3_text_parameters,
    ch3_radii_variation,
    ch3_radii_asymmetry,
    ch3_stiffness_variation,
    ch3_stiffness_asymmetry,
    ch3_switch_points,
    ch4_baseline,
    ch4_load,
    ch4_te,
    ch4_existence,
    ch5_bearing_stiffness,
    ch5_support_stiffness,
    ch5_mesh_bearing,
    ch5_backlash_bearing,
    ch6_housing_identification,
    ch6_housing_coupling,
    ch6_external_excitation,
    ch7_propshaft_modes,
    ch7_propshaft_coupling,
    sensitivity_ch3,
    sensitivity_rotor,
    design_rotor,
    design_damping,
)


def study_names() -> list[str]:
    """Names of the registered studies, in registry order."""
    return [s.NAME for s in STUDIES]


def get_study(name: str) -> ModuleType:
    """The study module called `name` (e.g. ``"ch3-validation"``); ValueError if there is none."""
    for s in STUDIES:
        if s.NAME == name:
            return s
    raise ValueError(f"unknown study {name!r}; expected one of: {', '.join(study_names())}")


def run_study(name: str, out, quick: bool = False) -> dict:
    """Run study `name` into the folder `out` (created if missing) and return its summary.

    The folder is checked before any computation ([`hypoidjax.io.prepare_output_dir`][]);
    ``summary.json`` is written from the returned summary if the study did not write it itself.
    """
    study = get_study(name)
    out = prepare_output_dir(out)
    summary = study.run(out, quick=quick)
    if not (out / "summary.json").exists():
        write_json(out / "summary.json", summary)
    return summary
