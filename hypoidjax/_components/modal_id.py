"""Modal parameter identification from frequency response functions (section 6.3).

Given a receptance FRF matrix ``H[k, o, i]`` (frequency line ``k``, response DOF ``o``, input DOF
``i``, complex, [m/N]) this module identifies the poles ``λ_r = -ζ_r ω_r + j ω_r sqrt(1-ζ_r²)``,
the complex mode shapes and their modal scaling, and returns a [`hypoidjax.ModalModel`][]
(natural frequencies, damping ratios, mass-normalised shapes at the measured DOFs) that
re-synthesises the FRFs.

**Poles: the first-order unified matrix polynomial approach** (UMPA; Allemang and Brown 1998,
eqs 6.13-6.15). The FRFs obey the first-order matrix polynomial

$$[A_1] (j\\omega) [H(\\omega)] + [A_0] [H(\\omega)] = [B_0],$$

solved in the least-squares sense over all frequency lines with either ``A1 = I`` (eq 6.14,
``normalisation="a1"``) or ``A0 = I`` (eq 6.15, ``normalisation="a0"``); the poles are the
eigenvalues of ``-A0`` (resp. ``-A1⁻¹``) and the eigenvectors the mode shapes. The matrix size
(the *model order*: it gives that many poles) is set by first projecting the responses on
their leading principal components, which is how the order is swept for the stabilisation
diagram. Coefficients are real (the data are stacked with their complex conjugates), so poles
come in conjugate pairs.

**Residues and modal scaling**, two options:

- ``residues="lsfd"`` (default): a global least-squares fit of all FRFs on the identified poles,
  ``H = Σ_r R_r/(jω-λ_r) + R_r*/(jω-λ_r*) + UR - LR/ω²`` (upper and lower residuals), then a
  rank-one split of each residue matrix ``R_r``.
- ``residues="efrf"``: the text's enhanced FRF (eFRF) per mode, ``eH_r = ψ_r⁺ H l_r* / |l_r|²``
  (weighting the FRFs by the pseudo-inverse of the mode shapes so one mode dominates), and the
  single-DOF linear least-squares fit of eqs 6.16-6.17, ``jω eH - λ_r eH - S_r = 0``, for the
  pole and the modal scaling ``S_r``.

With reciprocity (the inputs are measured DOFs, `input_dofs`), ``R_r = S_r ψ_r ψ_r,inᵀ`` and
for a proportionally damped structure the mass-normalised real shape is
``φ_r = ψ_r sqrt(2 j ω_dr S_r)``.

Identification is numpy (it is not traced); its result is an `eqx.Module` with array leaves.
"""

from dataclasses import dataclass, field

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Complex, Float

from .._validation import check_int, check_nonnegative, check_positive


_arr = lambda a: jnp.asarray(a, float)


def _bad(where: str, name: str, value, expected: str) -> ValueError:
    return ValueError(f"`{where}({name}=...)` got {value}; expected {expected}.")


class ModalModel(eqx.Module):
    """Real normal-mode model at a set of measured DOFs (proportional/modal damping).

    **Arguments:**

    - `omega`: undamped natural frequencies ω_r [rad/s], shape ``(n_modes,)``, > 0.
    - `zeta`: modal damping ratios ζ_r [-], ≥ 0.
    - `shapes`: mass-normalised mode shapes at the measured DOFs, ``(n_dof, n_modes)``
      [m/(kg^½ m)]: ``φ_rᵀ M φ_r = 1``.
    - `input_dofs`: indices (into the measured DOFs) where forces are applied (static).

    The receptance is ``H(ω) = Σ_r φ_r φ_r,inᵀ / (ω_r² - ω² + 2 j ζ_r ω_r ω)``.
    """

    omega: Float[Array, " n_modes"] = eqx.field(converter=_arr)
    zeta: Float[Array, " n_modes"] = eqx.field(converter=_arr)
    shapes: Float[Array, "n_dof n_modes"] = eqx.field(converter=_arr)
    input_dofs: tuple[int, ...] = eqx.field(static=True, default=())

    def __check_init__(self):
        w = "ModalModel"
        check_positive(w, "omega", self.omega)
        check_nonnegative(w, "zeta", self.zeta)
        n = self.omega.shape
        if self.omega.ndim != 1 or self.zeta.shape != n:
            raise _bad(w, "zeta", self.zeta.shape, f"shape {n} like omega")
        if self.shapes.ndim != 2 or self.shapes.shape[1] != n[0]:
            raise _bad(w, "shapes", self.shapes.shape, f"(n_dof, {n[0]})")
        for d in self.input_dofs:
            if not 0 <= d < self.shapes.shape[0]:
                raise _bad(w, "input_dofs", self.input_dofs, f"indices in [0, {self.shapes.shape[0]})")

    @property
    def n_modes(self) -> int:
        return self.omega.shape[0]

    @property
    def frequencies_hz(self):
        return self.omega / (2 * jnp.pi)

    @property
    def poles(self) -> Complex[Array, " n_modes"]:
        """Poles ``λ_r`` (upper half-plane) [rad/s]."""
        wd = self.omega * jnp.sqrt(jnp.clip(1 - self.zeta**2, 0.0))
        return -self.zeta * self.omega + 1j * wd

    def truncate(self, n_modes: int) -> "ModalModel":
        """The first `n_modes` modes (in stored order)."""
        n = check_int("ModalModel.truncate", "n_modes", n_modes, 1)
        if n > self.n_modes:
            raise _bad("ModalModel.truncate", "n_modes", n, f"an integer <= {self.n_modes}")
        return ModalModel(self.omega[:n], self.zeta[:n], self.shapes[:, :n], self.input_dofs)

    def frf(self, freqs_hz, inputs=None) -> Complex[Array, "nf n_dof n_in"]:
        """Receptance [m/N] at `freqs_hz` [Hz]; `inputs` defaults to `input_dofs`."""
        inputs = self.input_dofs if inputs is None else tuple(inputs)
        w = 2 * jnp.pi * jnp.asarray(freqs_hz, float)
        den = self.omega**2 - w[:, None] ** 2 + 2j * self.zeta * self.omega * w[:, None]
        phi_in = self.shapes[jnp.asarray(inputs, int), :]
        return jnp.einsum("or,kr,ir->koi", self.shapes, 1.0 / den, phi_in)


# Poles: first-order UMPA.


def _check_frf(where: str, freqs_hz, H) -> tuple[np.ndarray, np.ndarray]:
    f = np.asarray(freqs_hz, float)
    H = np.asarray(H)
    if f.ndim != 1 or f.size < 2:
        raise _bad(where, "freqs_hz", f"shape {f.shape}", "a 1-D array of at least 2 frequencies")
    if not np.all(np.isfinite(f)) or np.any(f < 0) or np.any(np.diff(f) <= 0):
        raise _bad(where, "freqs_hz", np.array2string(f, threshold=6), "strictly increasing values >= 0 [Hz]")
    if H.ndim == 2:
        H = H[:, :, None]
    if H.ndim != 3 or H.shape[0] != f.size:
        raise _bad(where, "H", f"shape {H.shape}", f"(n_freq={f.size}, n_out, n_in)")
    if not np.all(np.isfinite(H)):
        raise _bad(where, "H", "non-finite entries", "finite values")
    return f, H.astype(complex)


def _lstsq(A, B, rcond=1e-12):
    """Minimum-norm least squares ``A x = B`` for tall `A` via QR and a small SVD (fast)."""
    Q, R = np.linalg.qr(A, mode="reduced")
    U, sv, Vh = np.linalg.svd(R)
    inv = np.where(sv > rcond * sv[0], 1 / np.where(sv > 0, sv, 1), 0.0)
    return Vh.T @ (inv[:, None] * (U.T @ (Q.T @ B)))


def _left_basis(X, k):
    """The `k` leading left singular vectors of a wide matrix `X` (via QR of Xᵀ)."""
    Q, R = np.linalg.qr(X.T, mode="reduced")
    return np.linalg.svd(R.T)[0][:, :k]


def _realify(*mats):
    """Stack complex column blocks with their conjugates as real columns (real coefficients)."""
    return [np.concatenate([m.real, m.imag], axis=1) for m in mats]


def umpa_first_order(freqs_hz, H, order: int, normalisation: str = "a1", augment: bool = True, weighting: bool = True):
    """Poles and shapes of the first-order UMPA model of size `order` (eqs 6.13-6.15).

    **Arguments:**

    - `freqs_hz`: frequency lines [Hz], strictly increasing. `H`: receptance ``(nf, n_out, n_in)``.
    - `order`: matrix size (number of poles); the responses are first projected on their
      `order` leading principal components.
    - `normalisation`: ``"a1"`` (``A1 = I``, eq 6.14) or ``"a0"`` (``A0 = I``, eq 6.15).
    - `augment`: append the pseudo-responses ``jω H`` to the responses (then
      ``order <= 2 n_out``, else ``order <= n_out``). Needed whenever the modes are (nearly)
      real: the receptances of N real normal modes span only N response directions, too few
      for the 2N poles of a first-order model; with ``[H; jωH]`` (the state-space output) they
      span 2N.
    - `weighting`: divide each spectral line by its norm before the fit (the model is linear in
      ``H``, so this weighting leaves exact data exact and balances proportional noise).

    **Returns:** ``(poles, shapes)``: all `order` eigenvalues [rad/s] and the corresponding
    shapes at the measured DOFs ``(n_out, order)``.
    """
    where = "umpa_first_order"
    f, H = _check_frf(where, freqs_hz, H)
    prep = _umpa_prepare(f, H, augment, weighting)
    order = check_int(where, "order", order, 1)
    if order > prep["U"].shape[1]:
        raise _bad(where, "order", order, f"an integer <= {prep['U'].shape[1]} ({'2 n_out' if augment else 'n_out'})")
    if normalisation not in ("a1", "a0"):
        raise _bad(where, "normalisation", repr(normalisation), "'a1' or 'a0'")
    return _umpa_solve(prep, order, normalisation)


def _umpa_prepare(f, H, augment, weighting):
    """Scaled, weighted data and the principal response basis (shared by every order)."""
    nf, no, ni = H.shape
    wscale = 2 * np.pi * f[-1]
    s = 1j * 2 * np.pi * f / wscale  # scaled for conditioning
    Hs = H / np.max(np.abs(H))
    # Line weights: equalise the spectral lines (relative noise; every mode counts).
    wk = 1 / np.linalg.norm(Hs, axis=(1, 2)) if weighting else np.ones(nf)
    if augment:  # velocity pseudo-responses: the state-space output [x; x'] spans 2N directions
        Hs = np.concatenate([Hs, s[:, None, None] * Hs], axis=1)
    big = (Hs * wk[:, None, None]).transpose(1, 0, 2).reshape(Hs.shape[1], nf * ni)
    U = _left_basis(np.concatenate([big.real, big.imag], axis=1), Hs.shape[1])
    return dict(s=s, Hs=Hs, wk=wk, U=U, wscale=wscale, n_out=no)


def _umpa_solve(prep, order, normalisation):
    s, Hs, wk, wscale = prep["s"], prep["Hs"], prep["wk"], prep["wscale"]
    U = prep["U"][:, :order]
    nf, _, ni = Hs.shape
    Hr = np.einsum("on,koi->kni", U, Hs)  # (nf, order, ni)
    colw = np.repeat(wk, ni)
    Hcols = Hr.transpose(1, 0, 2).reshape(order, nf * ni) * colw
    sH = (Hr * s[:, None, None]).transpose(1, 0, 2).reshape(order, nf * ni) * colw
    eye = np.tile(np.eye(ni), (1, nf)) * colw
    if normalisation == "a1":  # [A0 B0] [H; -I] = -s H
        X, Y = _realify(np.vstack([Hcols, -eye]), -sH)
    else:  # [A1 B0] [s H; -I] = -H
        X, Y = _realify(np.vstack([sH, -eye]), -Hcols)
    A = _lstsq(X.T, Y.T).T[:, :order]
    lam, V = np.linalg.eig(-A) if normalisation == "a1" else np.linalg.eig(-np.linalg.pinv(A))
    return lam * wscale, (U @ V)[: prep["n_out"]]


def _pole_props(lam):
    wn = np.abs(lam)
    return wn / (2 * np.pi), -lam.real / np.where(wn > 0, wn, 1.0)


@dataclass
class StabilisationDiagram:
    """Poles per model order: ``orders[j]`` and ``poles[j]`` (upper half-plane, in band)."""

    orders: list = field(default_factory=list)
    poles: list = field(default_factory=list)
    stable: list = field(default_factory=list)

    def stability_count(self, tol_f=0.01, tol_z=0.1) -> np.ndarray:
        """For each pole of the highest order: in how many lower orders it reappears."""
        last = self.poles[-1]
        fr, zr = _pole_props(last)
        count = np.zeros(last.size, int)
        for lam in self.poles[:-1]:
            if not lam.size:
                continue
            fp, zp = _pole_props(lam)
            j = np.argmin(np.abs(fp[None] - fr[:, None]), axis=1)
            count += (np.abs(fp[j] - fr) <= tol_f * fr) & (np.abs(zp[j] - zr) <= tol_z * zr + 2e-3)
        return count

    def add(self, order, lam, prev, tol_f=0.01, tol_z=0.05):
        fr, zr = _pole_props(lam)
        st = np.zeros(lam.size, bool)
        if prev is not None and prev.size:
            fp, zp = _pole_props(prev)
            for k in range(lam.size):
                j = np.argmin(np.abs(fp - fr[k]))
                st[k] = abs(fp[j] - fr[k]) <= tol_f * fr[k] and abs(zp[j] - zr[k]) <= tol_z * max(zr[k], 1e-3) + 1e-4
        self.orders.append(order)
        self.poles.append(lam)
        self.stable.append(st)


def _physical(lam, band, max_zeta):
    fr, zr = _pole_props(lam)
    return (lam.imag > 0) & (zr > 0) & (zr < max_zeta) & (fr >= band[0]) & (fr <= band[1])


# Residues.


def _lsfd_basis(s, lam, residuals: bool):
    cols = []
    for l in lam:
        a, b = 1 / (s - l), 1 / (s - np.conj(l))
        cols += [a + b, 1j * (a - b)]
    if residuals:
        cols += [np.ones_like(s), 1.0 / np.where(s == 0, 1e-300, s) ** 2]  # UR, LR/s² = -LR/ω²
    return np.stack(cols, axis=1)


def lsfd_residues(freqs_hz, H, poles, residuals: bool = True, weighting: bool = True):
    """Global least-squares residues on fixed poles (least-squares frequency domain).

    Every FRF is fitted with the same basis ``1/(jω-λ_r)``, ``1/(jω-λ_r*)`` (real-valued
    system: conjugate residues) plus, with `residuals`, an upper residual (constant) and a lower
    residual (``1/(jω)²``) for the modes outside the band; `weighting` divides each spectral line
    by its FRF norm (relative noise).

    **Returns:** ``(R, UR, LR)``: residue matrices ``(n_modes, n_out, n_in)`` [m/(N s)], upper
    residual ``(n_out, n_in)`` [m/N] and lower residual ``(n_out, n_in)`` [m/(N s²)]
    (``H ≈ Σ R_r/(jω-λ_r) + c.c. + UR + LR/(jω)²``).
    """
    f, H = _check_frf("lsfd_residues", freqs_hz, H)
    nf, no, ni = H.shape
    lam = np.asarray(poles, complex)
    wscale = 2 * np.pi * f[-1]
    s = 1j * 2 * np.pi * f / wscale
    if residuals and f[0] == 0:
        s, H = s[1:], H[1:]
    P = _lsfd_basis(s, lam / wscale, residuals)
    rhs = H.reshape(s.size, no * ni)
    wk = 1 / np.linalg.norm(rhs, axis=1) if weighting else np.ones(s.size)
    P, rhs = P * wk[:, None], rhs * wk[:, None]
    A = np.concatenate([P.real, P.imag], axis=0)
    norms = np.linalg.norm(A, axis=0)
    b = np.concatenate([rhs.real, rhs.imag], axis=0)
    x = _lstsq(A / norms, b) / norms[:, None]
    n = lam.size
    R = (x[0 : 2 * n : 2] + 1j * x[1 : 2 * n : 2]).reshape(n, no, ni) * wscale
    if residuals:
        UR = x[2 * n].reshape(no, ni)
        LR = x[2 * n + 1].reshape(no, ni) * wscale**2
    else:
        UR = LR = np.zeros((no, ni))
    return R, UR, LR


def efrf_sdof(freqs_hz, H, shapes, input_dofs, r: int, lam0=None, half_bands: float = 3.0):
    """Enhanced FRF of mode `r` and its single-DOF fit (eqs 6.16-6.17).

    ``eH_r(ω) = ψ_r⁺ H(ω) conj(ψ_r,in) / |ψ_r,in|²`` with ``ψ_r⁺`` row `r` of the pseudo-inverse
    of the shapes ``Ψ`` (n_out × n_modes): the "weighting" of the FRFs by the mode to be
    enhanced, so that the eFRF is (nearly) one mode. The text's one-sided linear fit
    ``jω eH - λ_r eH - S_r = 0`` (6.16-6.17) ignores the conjugate term ``S_r*/(jω-λ_r*)``,
    which a receptance eFRF contains at full weight; the fit here keeps it and stays linear:
    ``((jω)² + a₁ jω + a₀) eH = b₁ jω + b₀`` with real ``a₁ = -2 Re λ``, ``a₀ = |λ|²``,
    ``b₁ = 2 Re S``, ``b₀ = -2 Re(S λ*)``, over ± `half_bands` half-power bandwidths around
    the initial pole `lam0` (all lines if ``None``).

    **Returns:** ``(eH, lam, S)``: the eFRF at every line, the pole [rad/s] and the modal
    scaling ``S_r`` [1/(kg s)].
    """
    f, H = _check_frf("efrf_sdof", freqs_hz, H)
    psi = np.asarray(shapes, complex)
    pinv = np.linalg.pinv(psi)
    lin = psi[list(input_dofs), r]
    eH = np.einsum("o,koi,i->k", pinv[r], H, lin.conj()) / np.vdot(lin, lin).real
    w = 2 * np.pi * f
    sel = np.ones(f.size, bool)
    if lam0 is not None:
        sel = np.abs(w - abs(lam0)) <= half_bands * max(-lam0.real, 1e-6 * abs(lam0))
        if sel.sum() < 4:
            sel = np.argsort(np.abs(w - abs(lam0)))[:4]
    sc = w.max()
    s, e = 1j * w[sel] / sc, eH[sel]
    A = np.stack([s * e, e, -s, -np.ones_like(s)], axis=1)
    A = np.concatenate([A.real, A.imag], 0)
    b = np.concatenate([(-(s**2) * e).real, (-(s**2) * e).imag])
    a1, a0, b1, b0 = _lstsq(A, b[:, None])[:, 0]
    lam = (-a1 + np.sqrt(complex(a1**2 - 4 * a0))) / 2
    lam = complex(lam.real, abs(lam.imag))
    x = b1 / 2
    y = (-b0 / 2 - x * lam.real) / lam.imag
    return eH, lam * sc, complex(x, y) * sc


# Driver.


@dataclass
class Identification:
    """Everything an identification produced (numpy; the model itself is `model`).

    - `model`: the [`hypoidjax.ModalModel`][] (real normal modes, mass-normalised).
    - `poles`: identified complex poles [rad/s]; `complex_shapes`: ``ψ_r`` at the measured DOFs
      (unit norm); `scaling`: modal scaling ``S_r`` (``R_r = S_r ψ_r ψ_r,inᵀ``).
    - `residues`, `upper_residual`, `lower_residual`: the global LS fit (``residues="lsfd"``).
    - `complexity`: ``|Im φ|/|φ|`` of each mass-normalised shape (0 for real normal modes).
    - `stabilisation`: a [`StabilisationDiagram`][] over the model orders tried.
    - `efrf`: eFRFs per mode, when ``residues="efrf"``.
    """

    model: ModalModel
    poles: np.ndarray
    complex_shapes: np.ndarray
    scaling: np.ndarray
    residues: np.ndarray
    upper_residual: np.ndarray
    lower_residual: np.ndarray
    complexity: np.ndarray
    stabilisation: StabilisationDiagram
    efrf: np.ndarray | None = None

    def synthesise(self, freqs_hz, with_residuals: bool = True) -> np.ndarray:
        """Re-synthesised receptance from poles and residues (plus residuals)."""
        s = 1j * 2 * np.pi * np.asarray(freqs_hz, float)
        out = np.einsum("roi,kr->koi", self.residues, 1 / (s[:, None] - self.poles))
        out += np.einsum("roi,kr->koi", self.residues.conj(), 1 / (s[:, None] - self.poles.conj()))
        if with_residuals:
            with np.errstate(divide="ignore", invalid="ignore"):
                lr = np.where(s[:, None, None] == 0, 0, self.lower_residual / s[:, None, None] ** 2)
            out += self.upper_residual + lr
        return out


def identify_modes(
    freqs_hz,
    H,
    n_modes: int,
    input_dofs,
    *,
    max_order: int | None = None,
    min_order: int | None = None,
    normalisation: str = "a1",
    residues: str = "lsfd",
    band_hz=None,
    max_zeta: float = 0.3,
    augment: bool = True,
) -> Identification:
    """Identify `n_modes` modes from receptance FRFs (UMPA poles, LSFD or eFRF scaling).

    **Arguments:**

    - `freqs_hz`: frequency lines [Hz], strictly increasing, ≥ 0.
    - `H`: receptance ``(n_freq, n_out, n_in)`` [m/N].
    - `n_modes`: number of modes to identify (≥ 1; ``2 n_modes <= max_order``; at most
      ``n_out`` modes with `augment`, ``n_out / 2`` without).
    - `input_dofs`: for each input, the index of the measured response DOF it acts on
      (reciprocity gives the mass normalisation).
    - `max_order`, `min_order`: the model orders (matrix sizes) of the stabilisation sweep
      (default ``2 n_modes .. 2 n_modes + 10``, capped by the response count); poles come
      from `max_order`.
    - `augment`: velocity pseudo-responses, see [`umpa_first_order`][] (default on).
    - `normalisation`: ``"a1"`` (eq 6.14) or ``"a0"`` (eq 6.15).
    - `residues`: ``"lsfd"`` (global least squares) or ``"efrf"`` (eqs 6.16-6.17).
    - `band_hz`: ``(f_lo, f_hi)`` in which poles are accepted; default the data's range.
    - `max_zeta`: poles with larger damping ratio are treated as computational.

    Among the physical poles at `max_order` (upper half-plane, ``0 < ζ < max_zeta``, in band),
    those stable against the next lower order come first; ties and the remainder are ranked by
    their peak contribution ``|R_r| / |Re λ_r|``; the `n_modes` best are kept, sorted by frequency.

    **Raises:** `ValueError` for inconsistent shapes, non-increasing frequencies, bad options,
    or when fewer than `n_modes` physical poles are found.
    """
    where = "identify_modes"
    f, H = _check_frf(where, freqs_hz, H)
    nf, no, ni = H.shape
    n_modes = check_int(where, "n_modes", n_modes, 1)
    cap = 2 * no if augment else no  # largest first-order model
    if 2 * n_modes > cap:
        raise _bad(where, "n_modes", n_modes, f"at most {cap // 2} (a first-order model of size {cap} has {cap} poles)")
    input_dofs = tuple(int(d) for d in np.atleast_1d(input_dofs))
    if len(input_dofs) != ni or any(not 0 <= d < no for d in input_dofs):
        raise _bad(where, "input_dofs", input_dofs, f"{ni} indices in [0, {no})")
    if residues not in ("lsfd", "efrf"):
        raise _bad(where, "residues", repr(residues), "'lsfd' or 'efrf'")
    max_order = min(cap, 2 * n_modes + 10) if max_order is None else check_int(where, "max_order", max_order, 1)
    min_order = 2 * n_modes if min_order is None else check_int(where, "min_order", min_order, 1)
    if not 2 * n_modes <= max_order <= cap:
        raise _bad(where, "max_order", max_order, f"an integer in [2 n_modes = {2 * n_modes}, {cap}]")
    min_order = min(min_order, max_order)
    band = (f[0], f[-1]) if band_hz is None else tuple(float(b) for b in band_hz)
    if len(band) != 2 or not band[0] < band[1]:
        raise _bad(where, "band_hz", band_hz, "(f_lo, f_hi) with f_lo < f_hi [Hz]")

    diagram = StabilisationDiagram()
    prev = None
    orders = list(range(min_order, max_order + 1, 2))
    if orders[-1] != max_order:
        orders.append(max_order)
    if normalisation not in ("a1", "a0"):
        raise _bad(where, "normalisation", repr(normalisation), "'a1' or 'a0'")
    prep = _umpa_prepare(f, H, augment, weighting=True)
    for order in orders:
        lam, psi = _umpa_solve(prep, order, normalisation)
        keep = _physical(lam, band, max_zeta)
        diagram.add(order, lam[keep], prev)
        prev = lam[keep]
        last = (lam[keep], psi[:, keep])
    lam, psi = last
    if lam.size < n_modes:
        raise _bad(where, "n_modes", n_modes, f"at most the {lam.size} physical poles found up to order {max_order}")
    count = diagram.stability_count()
    # Peak contribution of each pole relative to the data level at its frequency.
    R_all = lsfd_residues(f, H, lam)[0]
    level = np.linalg.norm(H, axis=(1, 2))[
        np.searchsorted(f, np.clip(np.abs(lam) / (2 * np.pi), f[0], f[-1])).clip(0, nf - 1)
    ]
    amp = np.linalg.norm(R_all.reshape(lam.size, -1), axis=1) / np.abs(lam.real) / level
    rank = np.lexsort((-amp, -count))[:n_modes]
    sel = rank[np.argsort(np.abs(lam[rank]))]
    lam, psi = lam[sel], psi[:, sel]
    psi = psi / np.linalg.norm(psi, axis=0)
    psi = psi * np.exp(-0.5j * np.angle(np.sum(psi**2, axis=0)))  # as real as possible

    efrf = None
    if residues == "lsfd":
        R, UR, LR = lsfd_residues(f, H, lam)
        shapes, S = [], []
        for r in range(lam.size):
            U, sv, Vh = np.linalg.svd(R[r])
            u = U[:, 0]
            w = sv[0] * Vh[0]  # R_r ≈ u wᵀ
            uin = u[list(input_dofs)]
            S.append(np.vdot(uin, w) / np.vdot(uin, uin))  # w ≈ S u_in
            shapes.append(u)
        psi, S = np.stack(shapes, 1), np.asarray(S)
    else:
        efrf, S, lam_new = [], [], []
        for r in range(lam.size):
            eH, l_r, S_r = efrf_sdof(f, H, psi, input_dofs, r, lam0=lam[r])
            if not (l_r.real < 0 and abs(abs(l_r) / abs(lam[r]) - 1) < 0.1):
                l_r = lam[r]  # the SDOF refit left the pole's neighbourhood: keep the UMPA pole
            efrf.append(eH)
            S.append(S_r)
            lam_new.append(l_r)
        efrf, S, lam = np.stack(efrf), np.asarray(S), np.asarray(lam_new)
        R = np.einsum("r,or,ir->roi", S, psi, psi[list(input_dofs)])
        UR = LR = np.zeros((no, ni))

    wn = np.abs(lam)
    zeta = -lam.real / wn
    phi = psi * np.sqrt(2j * lam.imag * S)
    # Fix the arbitrary sign: largest component positive.
    idx = np.argmax(np.abs(phi), axis=0)
    phi = phi * np.sign(phi[idx, np.arange(lam.size)].real)
    complexity = np.linalg.norm(phi.imag, axis=0) / np.linalg.norm(phi, axis=0)
    model = ModalModel(wn, zeta, phi.real, input_dofs)
    return Identification(model, lam, psi, S, R, UR, LR, complexity, diagram, efrf)


def frf_error(H_ref, H) -> float:
    """Relative FRF error ``‖H - H_ref‖ / ‖H_ref‖`` (Frobenius over all lines and DOFs)."""
    H_ref, H = np.asarray(H_ref), np.asarray(H)
    return float(np.linalg.norm(H - H_ref) / np.linalg.norm(H_ref))


def receptance(M, C, K, freqs_hz, outputs=None, inputs=None):
    """Receptance ``(K - ω² M + jωC)⁻¹`` [m/N] of a linear system, rows `outputs`, columns `inputs`.

    `outputs`, `inputs`: DOF indices (default: all DOFs; `inputs` defaults to `outputs`). Or
    `outputs` is a matrix ``T`` (n_meas × n_dof) mapping DOFs to measured responses; `inputs`
    then indexes the measured responses (forces act through ``Tᵀ``; default all of them).
    """
    M, C, K = (np.asarray(a, float) for a in (M, C, K))
    n = M.shape[0]
    eye = np.eye(n)
    if outputs is not None and np.ndim(outputs) == 2:
        T = np.asarray(outputs, float)
        Tin = T if inputs is None else T[list(inputs)]
    else:
        T = eye if outputs is None else eye[list(outputs)]
        Tin = T if inputs is None else eye[list(inputs)]
    w = 2 * np.pi * np.asarray(freqs_hz, float)
    Z = K[None] - w[:, None, None] ** 2 * M[None] + 1j * w[:, None, None] * C[None]
    X = np.linalg.solve(Z, np.broadcast_to(Tin.T, (w.size, n, Tin.shape[0])))
    return np.einsum("on,kni->koi", T, X)
