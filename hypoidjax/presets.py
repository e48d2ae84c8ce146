"""The dissertation's cases by name (Tables 3.1, 3.2, 4.1 and the parameter sets of Figs 3.4-3.7, 4.8, 4.10; Table 5.1).

`preset(name)` returns a [`hypoidjax.TorsionalGearPair`][] (``ch3-``, ``ch4-``, ``table-``) or a
[`hypoidjax.GearedRotor`][] (``ch5-``); `PRESETS` lists the names with a one-line
description. Unknown names are refused with the list of known ones.
"""

from collections.abc import Callable

from ._fourier import FourierSeries
from ._system import AbstractSystem
from ._systems.driveline_presets import DRIVELINE_PRESETS
from ._systems.rotor_presets import ROTOR_PRESETS
from ._systems.torsional import TorsionalGearPair


# Table 3.1 / 4.1: light-load baseline. Only the first mesh harmonic is used.
BASELINE = dict(
    Tp=0.1,
    zeta=0.03,
    eta=0.75,
    k_cos=-0.0405,
    k_sin=0.0294,
    lam_cos=0.01,
    lam_sin=0.0,
    e_cos=0.0,
    e_sin=-0.5,
    rp=1.0,
    rg=1.0,
    rk=1.0,
    rda=1.0,
    switch_width=0.0,
)

#: Blend width of the drive/coast switch for the asymmetric-radii presets (Fig 3.5). With
#: rp = rg ≠ 1 the excitation T̃p λp jumps at x̃ = -1 and g at x̃ = 0; the sampled HBM residual is
#: then discontinuous and Newton stalls where double-sided impact begins (Ω ≈ 0.446). Blending
#: over 0.01 moves the folds by < 2e-3 and the peak RMS by < 0.2 % against 0.005
#: (`hypoidjax study ch3-switch-points`).
ASYMMETRY_SWITCH_WIDTH = 0.01


def baseline_pair(**overrides) -> TorsionalGearPair:
    """The Table 3.1 baseline with any of the `BASELINE` keys overridden."""
    p = {**BASELINE, **overrides}
    unknown = set(p) - set(BASELINE)
    if unknown:
        raise ValueError(f"`baseline_pair` got unknown keys {sorted(unknown)}; known: {sorted(BASELINE)}")
    k = FourierSeries.from_harmonics(1.0, [p["k_cos"]], [p["k_sin"]])
    lam = FourierSeries.from_harmonics(1.0, [p["lam_cos"]], [p["lam_sin"]])
    c = FourierSeries.constant(1.0)
    te = FourierSeries.from_harmonics(0.0, [p["e_cos"]], [p["e_sin"]])
    return TorsionalGearPair(
        Tp=p["Tp"],
        zeta=p["zeta"],
        eta=p["eta"],
        k_d=k,
        k_c=k,
        c_d=c,
        c_c=c,
        lam_pd=lam,
        lam_pc=lam,
        lam_gd=lam,
        lam_gc=lam,
        te=te,
        rk=p["rk"],
        rda=p["rda"],
        rp=p["rp"],
        rg=p["rg"],
        switch_width=p["switch_width"],
    )


def table_3_2_pair() -> TorsionalGearPair:
    """The physical example of Table 3.2 built from its own inputs (see `PRESET_NOTES`).

    Its ωn is 4635 rad/s and η is 6.95, not the 4893 rad/s and 0.75 that the text pairs with
    it; the remaining dimensionless data (series, ζ) are taken from Table 3.1's pattern with
    the text's damping ratio, so this preset is for unit conversion, not for Fig 3.3.
    """
    ip, ig, lpd, lgd, kd, b, tp = 0.03, 0.08, 0.026, 0.1119, 1.2e8, 20e-6, 0.5
    me = 1.0 / (lpd**2 / ip + lgd**2 / ig)
    wn = (kd / me) ** 0.5
    cd = 2 * 0.03 * ip * wn / lpd**2  # the c that gives ζ = 0.03
    return TorsionalGearPair.from_physical(
        Ip=ip,
        Ig=ig,
        lam_pd=FourierSeries.from_harmonics(lpd, [0.01 * lpd]),
        lam_gd=FourierSeries.from_harmonics(lgd, [0.01 * lgd]),
        k_d=FourierSeries.from_harmonics(kd, [-0.0405 * kd], [0.0294 * kd]),
        c_d=cd,
        Tp=tp,
        backlash=b,
        te=FourierSeries.from_harmonics(0.0, [0.0], [-0.5 * b]),
    )


def _table() -> dict[str, tuple[str, Callable[[], AbstractSystem]]]:
    t: dict[str, tuple[str, Callable[[], AbstractSystem]]] = {}
    t["ch3-baseline"] = ("Table 3.1 light-load baseline (T̃p=0.1, ζ=0.03, η=0.75, ẽ3=-0.5)", baseline_pair)
    t["ch4-baseline"] = ("Table 4.1 (identical to Table 3.1)", baseline_pair)
    for tp in (0.3, 0.5):
        t[f"ch4-load-{tp}"] = (f"Fig 4.8: baseline with T̃p={tp}", lambda tp=tp: baseline_pair(Tp=tp))
    for e in (0.225, 0.115):
        t[f"ch4-te-{e}"] = (
            f"Fig 4.10: baseline with ẽ3=-{e} (baseline's sign)",
            lambda e=e: baseline_pair(e_sin=-e),
        )
    for v in (0.01, 0.1, 0.15, 0.18, 0.25):
        t[f"ch3-radii-variation-{v}"] = (
            f"Fig 3.4: λ̃·2={v} for all four radii",
            lambda v=v: baseline_pair(lam_cos=v),
        )
    for r in (0.85, 0.95, 1.0, 1.05, 1.15):
        w = 0.0 if r == 1.0 else ASYMMETRY_SWITCH_WIDTH
        t[f"ch3-radii-asymmetry-{r}"] = (
            f"Fig 3.5: rp=rg={r}" + (f", switch blended over {w}" if w else ""),
            lambda r=r, w=w: baseline_pair(rp=r, rg=r, switch_width=w),
        )
    for m in (1, 2, 4, 6, 8):
        t[f"ch3-stiffness-variation-{m}"] = (
            f"Fig 3.6: (k̃2, k̃3) = {m} x (-0.0405, 0.0294)",
            lambda m=m: baseline_pair(k_cos=-0.0405 * m, k_sin=0.0294 * m),
        )
    for r in (0.25, 0.5, 1.0, 2.0, 4.0):
        t[f"ch3-stiffness-asymmetry-{r}"] = (f"Fig 3.7: rk={r}", lambda r=r: baseline_pair(rk=r))
    t["table-3.2"] = ("Table 3.2 physical example built from its own inputs (ωn=4635 rad/s, η=6.95)", table_3_2_pair)
    t.update(ROTOR_PRESETS)
    t.update(DRIVELINE_PRESETS)
    return t


PRESETS = _table()

PRESET_NOTES = """\
Table 3.2 states ωn = 4893 rad/s for Ip=0.03 kg m², Ig=0.08 kg m², λpd1=0.026 m,
λgd1=0.1119 m, kd1=1.2e8 N/m. From those inputs med1 = 1/(λpd1²/Ip + λgd1²/Ig) = 5.585 kg and
ωn = sqrt(kd1/med1) = 4635 rad/s; η = Ip λgd1²/(Ig λpd1²) = 6.95, not Table 3.1's 0.75.
The text's 154-1947 Hz for Ω in [0.2, 2.5] follows from 4893 rad/s (155.7-1946.8 Hz).
"""


def preset_names() -> list[str]:
    return list(PRESETS)


def preset(name: str) -> AbstractSystem:
    """The named case. Raises ``ValueError`` listing the known names for an unknown one."""
    try:
        return PRESETS[name][1]()
    except KeyError:
        raise ValueError(f"unknown preset {name!r}; expected one of: {', '.join(PRESETS)}") from None
