"""Fig 3.5: effect of the directional rotation radii asymmetry rp = rg ∈ {0.85, 0.95, 1.0, 1.05, 1.15}.

Text: the asymmetry only affects the response in the double-sided impact range; the primary
peak frequency increases with the coast/drive ratio.
"""

import pathlib
import sys

import numpy as np


sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
import _branch_family as bf  # noqa: E402
from ch3_radii_variation import increasing  # noqa: E402


VALUES = (0.85, 0.95, 1.0, 1.05, 1.15)


def residual_against_reference(branches, ref_system, hb):
    """Per branch point: is it also a solution of the symmetric reference model?

    Returns ``(no_coast, residual)``: whether the point stays off the coast flank (x̃min ≥ -1) and
    the max-norm HBM residual of the reference model at the point's coefficients. Where the
    asymmetry does not act, the point solves the reference equations (residual ≈ 0).
    """
    import jax
    import jax.numpy as jnp

    res = jax.jit(jax.vmap(lambda c, w: jnp.max(jnp.abs(hb.residual(ref_system, c, w)))))
    out = []
    for b in branches:
        d = b.to_numpy()
        out.append((d["xmin"] >= -1.0, np.asarray(res(jnp.asarray(d["coeffs"]), jnp.asarray(d["omega"])))))
    return out


def asymmetry_run(out, quick, names, labels, title, study):
    branches, facts = bf.family(out, quick, names, labels, title)
    import hypoidjax as hj

    ref = labels.index(next(lab for lab in labels if lab.endswith("= 1.0")))
    rr = residual_against_reference(branches, hj.preset(names[ref]), branches[ref].hb)
    off, on = [], []
    for n, (no_coast, r) in zip(names, rr):
        facts[n]["max_reference_residual_without_coast_contact"] = float(r[no_coast].max()) if no_coast.any() else None
        facts[n]["max_reference_residual_with_coast_contact"] = float(r[~no_coast].max()) if (~no_coast).any() else None
        off += list(r[no_coast])
        on += list(r[~no_coast])
    peaks = [facts[n]["peak"] for n in names]
    checks = {
        # Off the coast flank every solution of an asymmetric case solves the symmetric equations.
        "only_double_sided_range_affected": bool(max(off) < 1e-6 and (not on or max(on) > 1e-4)),
        "branches_complete": all(f["result"] == "successful" for f in facts.values()),
        "primary_peak_omega_rises": increasing([p["omega"] for p in peaks]),
    }
    return branches, facts, checks


def run(out: pathlib.Path, quick: bool = False) -> dict:
    names = [f"ch3-radii-asymmetry-{r}" for r in VALUES]
    labels = [f"rp = rg = {r}" for r in VALUES]
    _, facts, checks = asymmetry_run(out, quick, names, labels, "Fig 3.5: radii asymmetry", "ch3-radii-asymmetry")
    summary = dict(
        study="ch3-radii-asymmetry",
        quick=quick,
        cases=facts,
        checks=checks,
        text="only the double-sided impact range is affected; peak frequency rises with rp = rg",
    )
    return bf.dump(out, summary)


if __name__ == "__main__":
    bf.main(run)
