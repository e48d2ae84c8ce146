"""Type aliases used across hypoidjax (jaxtyping, checked only in tests)."""

import numpy as np
from jaxtyping import Array, ArrayLike, Bool, Float, Int, Real


RealScalarLike = float | int | Real[ArrayLike, ""]
Scalar = Float[Array, ""]
DOFVector = Float[Array, " ndof"]
StateVector = Float[Array, " 2*ndof"]
#: Harmonic coefficients, layout ``[mean, cos 1, sin 1, ..., cos R, sin R]`` per DOF.
HarmonicCoeffs = Float[Array, "ncoeff ndof"]

__all__ = [
    "Array",
    "ArrayLike",
    "Bool",
    "DOFVector",
    "Float",
    "HarmonicCoeffs",
    "Int",
    "RealScalarLike",
    "Scalar",
    "StateVector",
    "np",
]
