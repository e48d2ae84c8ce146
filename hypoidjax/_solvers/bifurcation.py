"""Test functions, defining systems and location of bifurcations along a branch (section 4.3).

A branch ``R(x, Ω) = 0`` of periodic solutions (any discretisation of the protocol of
[`hypoidjax.HarmonicBalance`][]) with unknowns ``u = (x, Ω)`` loses stability where a
scalar test function changes sign between two neighbouring points:

| kind | test function | where it vanishes |
|---|---|---|
| fold | ``τ_Ω``, the Ω-component of the unit tangent | turning point, ``dΩ/ds = 0`` |
| period-doubling | ``Re ∏ (1 + μ_i)`` = ``det(Φ + I)`` | a real multiplier at −1 |
| Neimark-Sacker | ``Re ∏_{i<j} (μ_i μ_j − 1)`` (bialternate product) | a complex pair on ``|μ| = 1`` |

``μ_i`` are the Floquet multipliers of the monodromy ``Φ`` without the neutral rigid-mode pairs.
A sign change of the bialternate product is a Neimark-Sacker point only when a complex pair is on
the unit circle there (a real pair with ``μ_i μ_j = 1``, a neutral saddle, is not; it is discarded).

Each bracket is located by regula falsi (Illinois) on the test function along the curve: the
points of the bracket are parametrised by the distance ``s`` along their chord ``d`` and each
trial point is corrected back onto the curve by a bordered Newton in the plane
``d · (u - u_a) = s``. Iteration stops when the bracket's Ω-width is below `omega_tol` (default
1e-9) and its ``s``-width below ``sqrt(omega_tol)`` (at a fold Ω is stationary in ``s``), so
the located Ω is within about `omega_tol` of the zero of the discretisation's test function.

The fold and RMS-peak test functions are the rates of Ω and of the RMS along the curve, and
on an AFT branch they often jump across zero instead of crossing it: a corner of the branch,
where a sample crosses a kink of the force (the baseline's folds are such corners). Regula
falsi converges only linearly there, and a bracket closed in Ω can still sit below the
corner's Ω by the slope times its width. An iterate whose test value stays within a quarter of
the value of the end it replaces marks such a jump; the next iterates are corner steps
(`_corner_trial`): the meeting point of the two ends' tangent lines, moved past it by an
estimate of its error so that both ends close in; the bracket closes when its width in ``s``
is also below `omega_tol` over Ω's rate, and the last pass (the multipliers') solves the
corner itself, the meeting point of the closed bracket's lines (ch3 R = 16: the folds and the
peak in 47 iterations instead of 109, within 1.6e-12 of Ω's extremum on the curve by golden
section, where regula falsi was up to 2.1e-9 from it).

[`hypoidjax.fold_system`][] and [`hypoidjax.period_doubling_system`][] are the minimally augmented
defining systems ``G(u) = [R(x, Ω); g(u)]`` of the located points (``g`` the bordered-matrix
test function), square and regular at a simple fold / period doubling: pure functions of
``(system, u)`` to differentiate located points by the implicit function theorem.
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Complex, Float

from .._fourier import basis
from .._host import device_array
from .floquet import branch_multipliers, default_floquet_steps, monodromy, n_multipliers, system_multipliers


#: Kinds of located points. ``"peak"`` is the located maximum of the RMS (not a bifurcation).
KINDS = ("fold", "period-doubling", "neimark-sacker", "peak")
FOLD, PERIOD_DOUBLING, NEIMARK_SACKER, PEAK = range(4)


class BifurcationPoint(eqx.Module):
    """A located point of a branch.

    - `kind`: ``"fold"``, ``"period-doubling"``, ``"neimark-sacker"`` (or ``"peak"`` from
      [`hypoidjax.Branch.peak`][]).
    - `index`: the branch point just after the located point (the bracket is
      ``(index - 1, index)``).
    - `omega`: Ω. `coeffs`: all DOFs' harmonic coefficients ``(2R+1, ndof)``;
      `unknowns`: the discretisation's unknowns (flattened).
    - `multipliers`: Floquet multipliers there (largest modulus first, rigid modes removed).
    - `mean`, `rms` (of the output DOF minus its mean), `xmax`, `xmin` of the output DOF;
      `amplitude`: half its peak-to-peak value.
    - `test`: the test function's value (≈ 0); `converged`: the corrector converged and the
      bracket closed to `omega_tol`.

    The points a branch records (`Branch.bifurcations()`, `Branch.peak()`) hold NumPy arrays.
    Unpacks as ``(index, kind, omega)``, the per-point label form of earlier versions.
    """

    kind: str = eqx.field(static=True)
    index: int = eqx.field(static=True)
    omega: Float[Array, ""]
    coeffs: Float[Array, "ncoeff ndof"]
    unknowns: Float[Array, " N"]
    multipliers: Complex[Array, " m"]
    mean: Float[Array, ""]
    rms: Float[Array, ""]
    xmax: Float[Array, ""]
    xmin: Float[Array, ""]
    amplitude: Float[Array, ""]
    test: Float[Array, ""]
    converged: Bool[Array, ""]

    def __iter__(self):
        return iter((self.index, self.kind, float(self.omega)))

    def to_dict(self) -> dict:
        """JSON-serialisable summary (no coefficients)."""
        mu = np.asarray(self.multipliers)
        return {
            "kind": self.kind,
            "index": self.index,
            "omega": float(self.omega),
            "mean": float(self.mean),
            "rms": float(self.rms),
            "xmax": float(self.xmax),
            "xmin": float(self.xmin),
            "amplitude": float(self.amplitude),
            "converged": bool(self.converged),
            "multipliers": [[float(m.real), float(m.imag)] for m in mu[: min(4, len(mu))]],
        }


# ----------------------------------------------------------------------------- test functions
def fold_test(tangent) -> Float[Array, ""]:
    """Fold test function: the Ω-component of the unit tangent."""
    return tangent[-1]


def period_doubling_test(multipliers) -> Float[Array, ""]:
    """Period-doubling test function ``Re ∏ (1 + μ_i) = det(Φ + I)``."""
    return jnp.real(jnp.prod(1.0 + multipliers))


def neimark_sacker_test(multipliers) -> Float[Array, ""]:
    """Neimark-Sacker test function ``Re ∏_{i<j} (μ_i μ_j − 1)`` (the bialternate product)."""
    m = multipliers.shape[0]
    i, j = np.triu_indices(m, 1)
    return jnp.real(jnp.prod(multipliers[i] * multipliers[j] - 1.0))


def test_functions(multipliers, tangent) -> Float[Array, "3"]:
    """``[fold, period-doubling, Neimark-Sacker]`` test functions of one point."""
    return jnp.stack([fold_test(tangent), period_doubling_test(multipliers), neimark_sacker_test(multipliers)])


def branch_tests(multipliers, domega_ds) -> np.ndarray:
    """Test functions ``(P, 3)`` of every branch point from its stored multipliers and ``dΩ/ds``."""
    mu = np.asarray(multipliers)
    m = mu.shape[1]
    i, j = np.triu_indices(m, 1)
    pd = np.real(np.prod(1.0 + mu, axis=1))
    ns = np.real(np.prod(mu[:, i] * mu[:, j] - 1.0, axis=1)) if m > 1 else np.ones(len(mu))
    return np.stack([np.asarray(domega_ds, float), pd, ns], axis=1)


# ----------------------------------------------------------------------------- corrector
def bordered_newton(system, hb, shape, u_pred, border, tol, max_steps):
    """Newton on ``R(u) = 0, border · (u - u_pred) = 0`` with the structured AFT Jacobian.

    Returns ``(u, iterations, converged, tangent)``: converged means the residual max-norm at
    `u` is below `tol` and `u` is finite; `tangent` is the unit null vector of
    ``[∂R/∂X, ∂R/∂Ω]`` at `u`, oriented along `border` (``border · tangent > 0``). Each pass
    linearises at the current point and stops when the residual or the last update is
    negligible (one traced linearisation keeps the compile small). A pass solves the bordered
    system for the Newton update and for the tangent with one factorisation: the last pass's
    tangent is the one at `u` (a factorisation per step fewer than a separate solve for it).
    """
    n = int(np.prod(shape))
    e_last = jnp.zeros(n + 1).at[-1].set(1.0)

    def cond(c):
        return (c[1] <= max_steps) & ~c[2]

    def body(c):
        u, k, _, _, small_du = c
        r, jx, jw = hb.linearise(system, u[:-1].reshape(shape), u[-1])
        done = small_du | (jnp.max(jnp.abs(r)) < 0.01 * tol) | (k == max_steps)
        a = jnp.concatenate([jnp.concatenate([jx, jw[:, None]], axis=1), border[None, :]], axis=0)
        g = jnp.concatenate([r, jnp.dot(border, u - u_pred)[None]])
        sol = jnp.linalg.solve(a, jnp.stack([g, e_last], axis=1))
        du = -sol[:, 0]
        u_next = jnp.where(done, u, u + du)
        small = jnp.max(jnp.abs(du)) < 1e-9 * (1 + jnp.max(jnp.abs(u + du)))
        # After a negligible update one more pass evaluates the residual and Jacobian there.
        return u_next, k + 1, done, (r, sol[:, 1], u), small

    init = (u_pred, jnp.asarray(0), jnp.asarray(False), (jnp.zeros(n), e_last, u_pred), jnp.asarray(False))
    _, k, _, (r, t, u), _ = jax.lax.while_loop(cond, body, init)
    rnorm = jnp.max(jnp.abs(r))
    ok = jnp.isfinite(rnorm) & (rnorm < tol) & jnp.all(jnp.isfinite(u))
    return u, jnp.maximum(k - 1, 0), ok, t / jnp.linalg.norm(t)


def point_multipliers(system, hb, u, shape, floquet_steps: int):
    """Multipliers (rigid modes removed) of the solution ``u = (x, Ω)``."""
    x, w = u[:-1].reshape(shape), u[-1]
    return system_multipliers(system, monodromy(system, hb, hb.full_coeffs(system, x, w), w, floquet_steps))


def _rms(system, hb, u, shape, dof):
    c = hb.full_coeffs(system, u[:-1].reshape(shape), u[-1])[:, dof]
    return jnp.sqrt(0.5 * jnp.sum(c[1:] ** 2))


# ----------------------------------------------------------------------------- defining systems
def _bordered_scalar(a, border):
    """``g`` of ``[[A, b], [cᵀ, 0]] [v; g] = [0; 1]``; zero exactly where `A` is singular.

    ``border = (b, c)``; default the left and right singular vectors of the smallest singular
    value of `A` (held constant under differentiation, as the method requires).
    """
    if border is None:
        uu, _, vh = jnp.linalg.svd(jax.lax.stop_gradient(a))
        b, c = uu[:, -1], vh[-1]
    else:
        b, c = border
    n = a.shape[0]
    big = jnp.concatenate([jnp.concatenate([a, b[:, None]], axis=1), jnp.concatenate([c, jnp.zeros(1)])[None]], axis=0)
    return jnp.linalg.solve(big, jnp.zeros(n + 1).at[-1].set(1.0))[-1]


def _split(system, hb, u):
    shape = tuple(hb.unknown_shape(system))
    return u[:-1].reshape(shape), u[-1]


def fold_system(system, hb, u, border=None) -> Float[Array, " N+1"]:
    """Minimally augmented fold system ``[R(x, Ω); g(x, Ω)]`` of ``u = [x_flat, Ω]``.

    ``g`` is the bordered test function of ``∂R/∂x``; it vanishes exactly at a fold, and the
    Jacobian of this square system is regular at a simple fold (differentiate located folds
    through it by the implicit function theorem).

    **Arguments:** `system`, `hb` (any discretisation), `u` ``(N + 1,)``, `border` optional
    ``(b, c)`` border vectors (default: singular vectors at `u`, constant under autodiff).
    """
    x, w = _split(system, hb, u)
    r, jx, _ = hb.linearise(system, x, w)
    return jnp.concatenate([r, _bordered_scalar(jx, border)[None]])


def period_doubling_system(system, hb, u, border=None, floquet_steps: int | None = None) -> Float[Array, " N+1"]:
    """Minimally augmented period-doubling system ``[R(x, Ω); g(x, Ω)]`` of ``u = [x_flat, Ω]``.

    ``g`` is the bordered test function of ``Φ + I`` (Φ the monodromy of the solution, from
    [`hypoidjax.monodromy`][]); it vanishes where a multiplier is −1. Differentiable in forward
    mode (use `jax.jacfwd`: the monodromy's matrix exponentials square a data-dependent number
    of times).

    **Arguments:** as [`hypoidjax.fold_system`][], plus `floquet_steps` (default
    `default_floquet_steps(hb)`).
    """
    x, w = _split(system, hb, u)
    r = hb.residual(system, x, w).ravel()
    mono = monodromy(system, hb, hb.full_coeffs(system, x, w), w, floquet_steps or default_floquet_steps(hb))
    a = mono + jnp.eye(mono.shape[0])
    return jnp.concatenate([r, _bordered_scalar(a, border)[None]])


# ----------------------------------------------------------------------------- location
class _LocateOptions(eqx.Module):
    floquet_steps: int = eqx.field(static=True)
    stability: bool = eqx.field(static=True)
    dof: int = eqx.field(static=True)
    newton_steps: int = eqx.field(static=True)
    max_iterations: int = eqx.field(static=True)
    tol: Array
    omega_tol: Array
    #: Whether a fold or a peak gets the multipliers of its located point (a last corrector
    #: pass and a monodromy): not needed where the point only decides a merge (a coarse fold).
    multipliers: Array


class BracketEnds(eqx.Module):
    """What is known of a bracket's two ends from the branch: their test values `g` ``(2,)``
    and multipliers `mu` ``(2, m)``, used where `known` (the branch stores both, computed by
    the same corrector, tangent and monodromy the locator would run). Otherwise the locator
    evaluates the ends itself (a peak's RMS slope, or a bracket given by the user)."""

    g: Array
    mu: Array
    known: Array


def unknown_ends(system) -> BracketEnds:
    """`BracketEnds` that tell the locator to evaluate both ends."""
    m = n_multipliers(system)
    return BracketEnds(np.zeros(2), np.full((2, m), np.nan + 0j), np.asarray(False))


def _resolution(c, kind, opts):
    """The bracket width in ``s`` that locates Ω to `omega_tol`: ``sqrt(omega_tol)`` at a
    smooth zero (Ω is stationary in ``s`` at a fold and errs by ``κ s² / 2``); at a jump of the
    test function (``c["corner"]``), also `omega_tol` over Ω's rate in ``s`` (both ends can
    share an Ω below a corner's: Ω errs by the rate times the width)."""
    rate = jnp.where(
        kind == FOLD, jnp.maximum(jnp.abs(c["ma"]), jnp.abs(c["mb"])), jnp.abs(c["wb"] - c["wa"]) / (c["sb"] - c["sa"])
    )
    root = jnp.sqrt(opts.omega_tol)
    return jnp.where(c["corner"], jnp.minimum(root, opts.omega_tol / jnp.maximum(rate, 1e-300)), root)


def _closed(c, kind, opts):
    """Whether the bracket of the search state `c` locates Ω to `omega_tol`: its Ω-width is
    below that and its width in ``s`` below `_resolution`."""
    return (jnp.abs(c["wb"] - c["wa"]) <= opts.omega_tol) & (c["sb"] - c["sa"] <= _resolution(c, kind, opts))


def _opposite(ga, gb):
    """Whether test values `ga`, `gb` at a bracket's ends differ in sign (a zero between them)."""
    return jnp.sign(ga) != jnp.sign(gb)


#: Phases of `_locate`'s loop: the bracket's two ends, regula falsi, the multipliers at the end.
_END_A, _END_B, _FALSI, _FINAL, _DONE = range(5)

#: A fold's or peak's iterate whose slope is within this fraction of the slope of the end it
#: replaces marks a jump of the test function: the next iterate is a corner step (`_corner_trial`).
_JUMP_RATIO = 0.25


def _corner(c):
    """Where the tangent lines of F at the bracket's two ends meet, ``F = f_a + m_a (s - s_a)``
    and ``F = f_b + m_b (s - s_b)`` (F: Ω at a fold, the RMS at a peak; m its slope in s): the
    corner of F where its slope, the test function, jumps across the zero (a kink of the
    branch, where a harmonic-balance sample crosses a kink of the force). Exact for a corner
    between two straight pieces, second order in the distance otherwise. The middle of the
    bracket where the lines do not meet; the nearer end where they meet outside it."""
    sa, sb, ma, mb = c["sa"], c["sb"], c["ma"], c["mb"]
    sc = (c["fb"] - c["fa"] + ma * sa - mb * sb) / (ma - mb)
    return jnp.where(jnp.isfinite(sc), jnp.clip(sc, sa, sb), 0.5 * (sa + sb))


def _corner_trial(c, kind, opts):
    """The next iterate at a jump of the test function: the corner `_corner`, moved by an
    estimate δ of its error away from the last iterate (towards the end not replaced last), so
    that both ends close in on the corner; regula falsi, or the corner alone, leaves one end far
    from it. δ is twice the corner's change since the last corner step; where the far end's
    tangent line is the likely error (the first corner step, the same end replaced twice, the
    lines meeting outside the bracket), at least a tenth of the far end's distance from the
    corner, as that line's error is quadratic in it; at least a quarter of the resolution
    `_closed` asks for. Bisection where two corner steps did not halve the bracket (unless the
    far end is to be moved)."""
    sa, sb = c["sa"], c["sb"]
    width = sb - sa
    sc = _corner(c)
    toward = jnp.where(c["side"] == 1, -1.0, 1.0)  # side 1: the last iterate replaced the end b
    far = jnp.where(toward < 0, sa, sb)
    resolution = _resolution(c | dict(corner=jnp.asarray(True)), kind, opts)
    change = jnp.where(jnp.isfinite(c["est"]), 2 * jnp.abs(sc - c["est"]), 0.0)
    # The far end's line errs most: the first corner step, the same end replaced twice, or the
    # lines meeting outside the bracket (at the near end).
    stale = ~jnp.isfinite(c["est"]) | (c["side"] == c["side2"]) | (sc <= sa) | (sc >= sb)
    delta = jnp.maximum(jnp.where(stale, jnp.maximum(change, 0.1 * jnp.abs(far - sc)), change), 0.25 * resolution)
    s = sc + toward * delta
    s = jnp.where((s > sa) & (s < sb), s, 0.5 * (sc + far))
    return jnp.where((width > 0.5 * c["l2"]) & ~stale, 0.5 * (sa + sb), s)


def _search(system, hb, u_a, u_b, kind, opts: _LocateOptions, ends: BracketEnds | None):
    """The pieces of the regula-falsi (Illinois) search on test function `kind` between two
    points of the curve, with corner steps (`_corner_trial`) where a fold's or a peak's test
    function jumps, on a frozen `system`: ``(init, evaluate, needs_mu, update)``.

    A pass of the search is ``update(c, x, mu)`` with ``x = evaluate(c)`` (the corrected curve
    point of the pass) and `mu` its multipliers, wanted where ``needs_mu(c)``: `_locate` computes
    them in its loop; `_locate_round` stops there and leaves them to a program of their own.
    The first two passes evaluate the bracket's ends (skipped where `ends` are known), the next
    ones the regula-falsi iterates, and for a fold or a peak (whose iterations need no
    multipliers) a last pass solves the located point again (at a jump, the corner) and takes
    its multipliers.
    """
    shape = tuple(hb.unknown_shape(system))
    chord = u_b - u_a
    length = jnp.linalg.norm(chord)
    d = chord / length
    nan_mu = jnp.full(n_multipliers(system), jnp.nan + 0j)
    # Only period-doubling and Neimark-Sacker test functions need the multipliers in every
    # iteration; a fold or a peak gets them once, at the located point (Floquet is most of the
    # cost of an evaluation).
    every = (kind == KINDS.index("period-doubling")) | (kind == KINDS.index("neimark-sacker"))

    def corrected(s, near, s_near, t_near):
        """The curve point in the plane ``d · (u - u_a) = s``, and its tangent, from the
        predictor on the tangent `t_near` at `near` (the corrected point at `s_near` nearest the
        iterates), where it meets that plane; along the chord ``d`` where `t_near` is not known
        (``d`` itself) or far from ``d``."""
        dt = jnp.dot(d, t_near)
        along = jnp.where(dt > 0.5, t_near / jnp.where(dt > 0.5, dt, 1.0), d)
        u_pred = near + (s - s_near) * along
        u, _, ok, t = bordered_newton(system, hb, shape, u_pred, d, opts.tol, opts.newton_steps)
        return u, t, ok

    def rms_slope(u, t):  # only the peak's (RMS, test): the full coefficients' derivative, not free
        return jax.jvp(lambda uu: _rms(system, hb, uu, shape, opts.dof), (u,), (t,))

    def going_on(c):
        # Ends of one sign bracket no zero (one side of a peak, mostly): the search would only
        # halve the bracket to `omega_tol` (18 iterations on the light rotor) for a point that
        # is not converged and is discarded.
        ga, gb = c["ga"], c["gb"]
        going = (c["k"] < opts.max_iterations) & ~_closed(c, kind, opts)
        return going & (ga != 0) & (gb != 0) & _opposite(ga, gb)

    def after_search(go, ga, gb):  # the phase after the ends or an iterate
        wanted = opts.multipliers & _opposite(ga, gb)  # not for a point without a zero
        last = jnp.where(wanted, _FINAL, _DONE) if opts.stability else _DONE
        return jnp.where(go, _FALSI, jnp.where(every, _DONE, last))

    def needs_mu(c):
        return jnp.asarray(opts.stability) & (every | (c["phase"] == _FINAL))

    def evaluate(c):
        phase, sa, ga, sb, gb = c["phase"], c["sa"], c["ga"], c["sb"], c["gb"]
        falsi = (sa * gb - sb * ga) / (gb - ga)
        falsi = jnp.where(jnp.isfinite(falsi) & (falsi > sa) & (falsi < sb), falsi, 0.5 * (sa + sb))
        trial = jnp.where(c["corner"], _corner_trial(c, kind, opts), falsi)
        final = phase == _FINAL
        # The last pass solves the located point again (the same s, so the same point; at a jump,
        # the corner between the closed bracket's ends): at the top of the loop body the
        # corrector runs faster than behind a conditional.
        last = jnp.where(c["corner"], _corner(c), c["s"])
        s = jnp.where(phase == _END_A, 0.0, jnp.where(phase == _END_B, length, jnp.where(final, last, trial)))
        u, t, ok = corrected(s, c["u"], c["s"], c["t"])
        zeros = lambda uu, tt: (jnp.zeros(()), jnp.zeros(()))
        rms, slope = jax.lax.cond((kind == PEAK) & ~final, rms_slope, zeros, u, t)
        return dict(s=s, u=u, t=t, ok=ok, slope=slope, f=jnp.where(kind == PEAK, rms, u[-1]))

    def update(c, x, mu):
        phase = c["phase"]
        sa, ga, sb, gb, side = c["sa"], c["ga"], c["sb"], c["gb"], c["side"]
        final = phase == _FINAL
        same = final & ~c["corner"]  # the last pass solved the point it has; at a jump, the corner
        s, u, t, ok = x["s"], x["u"], x["t"], x["ok"]
        if opts.stability:
            tests = test_functions(mu, t)
        else:
            tests = jnp.stack([fold_test(t), jnp.nan, jnp.nan])
        g = jnp.concatenate([tests, x["slope"][None]])[kind]
        # The slope of F (Ω at a fold, the RMS at a peak) in s: g is its rate along the unit
        # tangent, and s advances by d · t along it.
        m = g / jnp.maximum(jnp.dot(d, t), 1e-3)

        # The ends: b replaces a as the result if its test value is smaller.
        keep_a = (phase == _END_B) & (jnp.abs(c["g"]) <= jnp.abs(g))
        # Regula falsi; Illinois: halve the stale end's value when the same end is kept twice.
        right = jnp.sign(g) == jnp.sign(gb)  # the zero is in [sa, s]
        in_falsi = phase == _FALSI
        # A jump: the iterate's slope is within a quarter of that of the end it replaces (a
        # smooth zero's regula falsi iterate is much nearer zero than that end).
        replaced = jnp.where(right, c["mb"], c["ma"])
        jump = (kind == FOLD) | (kind == PEAK)
        jump = jump & (jnp.abs(m - replaced) <= _JUMP_RATIO * jnp.abs(replaced))
        new_a, new_b = (phase == _END_A) | (in_falsi & ~right), (phase == _END_B) | (in_falsi & right)
        ga_new = jnp.where(
            phase == _END_A, g, jnp.where(in_falsi, jnp.where(right, jnp.where(side == 1, 0.5 * ga, ga), g), ga)
        )
        gb_new = jnp.where(
            phase == _END_B, g, jnp.where(in_falsi, jnp.where(right, g, jnp.where(side == -1, 0.5 * gb, gb)), gb)
        )
        sa_new = jnp.where(in_falsi & ~right, s, sa)
        sb_new = jnp.where(phase == _END_B, length, jnp.where(in_falsi & right, s, sb))
        wa_new = jnp.where((phase == _END_A) | (in_falsi & ~right), u[-1], c["wa"])
        wb_new = jnp.where((phase == _END_B) | (in_falsi & right), u[-1], c["wb"])
        new = c | dict(
            k=c["k"] + in_falsi,
            fa=jnp.where(new_a, x["f"], c["fa"]),
            ma=jnp.where(new_a, m, c["ma"]),
            fb=jnp.where(new_b, x["f"], c["fb"]),
            mb=jnp.where(new_b, m, c["mb"]),
            corner=jnp.where(in_falsi, jump, c["corner"]),
            est=jnp.where(in_falsi & c["corner"], _corner(c), c["est"]),
            # The bracket's widths before the last two corner steps (the bisection safeguard).
            l1=jnp.where(in_falsi, jnp.where(c["corner"], c["sb"] - c["sa"], jnp.inf), c["l1"]),
            l2=jnp.where(in_falsi, jnp.where(c["corner"], c["l1"], jnp.inf), c["l2"]),
            sa=sa_new,
            ga=ga_new,
            wa=wa_new,
            sb=sb_new,
            gb=gb_new,
            wb=wb_new,
            side=jnp.where(in_falsi, jnp.where(right, 1, -1), side),
            side2=jnp.where(in_falsi, side, c["side2"]),
            s=jnp.where(keep_a | same, c["s"], s),
            u=jnp.where(keep_a | same, c["u"], u),
            t=jnp.where(keep_a | same, c["t"], t),
            mu=jnp.where(keep_a, c["mu"], mu),
            # The test value stays the last iterate's (at a corner, one side's slope; the last pass
            # does not differentiate the RMS).
            g=jnp.where(keep_a | final, c["g"], g),
            ok=jnp.where(same, c["ok"], jnp.where(phase == _END_A, ok, c["ok"] & ok)),
        )
        searched = after_search(going_on(new), ga_new, gb_new)
        return new | dict(phase=jnp.where(phase == _END_A, _END_B, jnp.where(final, _DONE, searched)))

    zero = jnp.zeros(())
    if ends is None:
        ends = unknown_ends(system)
    # Known ends: the search starts at the first iterate, its result so far the better end.
    known = ends.known
    ga, gb = jnp.where(known, ends.g[0], 0.0), jnp.where(known, ends.g[1], 0.0)
    wa, wb = jnp.where(known, u_a[-1], 0.0), jnp.where(known, u_b[-1], 0.0)
    take_a = jnp.abs(ga) <= jnp.abs(gb)
    inf = jnp.full((), jnp.inf)
    init = dict(
        phase=jnp.asarray(_END_A),
        k=jnp.asarray(0),
        # F and its slope in s at the ends (`_corner`); a known end's slope is its test value
        # (d · t = 1 to second order in the bracket's turn).
        fa=wa,
        ma=ga,
        fb=wb,
        mb=gb,
        corner=jnp.asarray(False),
        est=jnp.full((), jnp.nan),
        l1=inf,
        l2=inf,
        sa=zero,
        ga=ga,
        wa=wa,
        sb=length,
        gb=gb,
        wb=wb,
        side=jnp.asarray(0),
        side2=jnp.asarray(0),
        s=jnp.where(known & ~take_a, length, zero),
        u=jnp.where(known & ~take_a, u_b, u_a),
        t=d,
        mu=jnp.where(known, jnp.where(take_a, ends.mu[0], ends.mu[1]), nan_mu),
        g=jnp.where(known, jnp.where(take_a, ga, gb), zero),
        ok=jnp.asarray(True),
    )
    init = init | dict(phase=jnp.where(known, after_search(going_on(init), ga, gb), _END_A))
    return init, evaluate, needs_mu, update


def _searched(out, kind, opts: _LocateOptions):
    """``(u, multipliers, test value, converged, iterations)`` of a finished search."""
    bracketed = _opposite(out["ga"], out["gb"])
    closed = _closed(out, kind, opts) | (out["g"] == 0)
    return out["u"], out["mu"], out["g"], out["ok"] & bracketed & closed, out["k"]


@eqx.filter_jit
def _locate(system, hb, u_a, u_b, kind, opts: _LocateOptions, ends: BracketEnds | None = None):
    """Regula falsi (Illinois) on test function `kind` between two points of the curve
    (`_search`), the multipliers computed in the loop where a pass needs them.

    One loop does it all, so that its program holds one copy of the corrector and one of the
    Floquet propagator (it held two and three: 14.4k lines of HLO, now 6.1k; compile about half).
    """
    system = system.frozen()
    shape = tuple(hb.unknown_shape(system))
    init, evaluate, needs_mu, update = _search(system, hb, u_a, u_b, kind, opts, ends)
    nan_mu = jnp.full(n_multipliers(system), jnp.nan + 0j)

    def body(c):
        x = evaluate(c)
        if opts.stability:
            mu = jax.lax.cond(
                needs_mu(c),
                lambda uu: point_multipliers(system, hb, uu, shape, opts.floquet_steps),
                lambda uu: nan_mu,
                x["u"],
            )
        else:
            mu = nan_mu
        return update(c, x, mu)

    return _searched(jax.lax.while_loop(lambda c: c["phase"] != _DONE, body, init), kind, opts)


def point_fields(hb, u, mu, g, ok, coeffs, dof: int, xp=jnp) -> dict:
    """The array fields of the `BifurcationPoint` at ``u = [x, Ω]`` whose DOFs' coefficients are
    `coeffs` ``(2R+1, ndof)``, computed with `xp` (`jax.numpy` in a program, NumPy on the host)."""
    c = coeffs[:, dof]
    phase = np.linspace(0.0, 2 * np.pi, 4 * hb.n_samples, endpoint=False)
    x = basis(phase, hb.n_harmonics) @ c
    return dict(
        omega=u[-1],
        coeffs=coeffs,
        unknowns=u[:-1],
        multipliers=mu,
        mean=c[0],
        rms=xp.sqrt(0.5 * xp.sum(c[1:] ** 2)),
        xmax=x.max(),
        xmin=x.min(),
        amplitude=0.5 * (x.max() - x.min()),
        test=g,
        converged=ok,
    )


#: Brackets per call of `_locate_round`, and points per call of `_masked_multipliers` (static
#: shapes: one compiled program for any count; more take more calls; padding costs nothing).
#: The light rotor's branch has 31 brackets and two peak sides.
LOCATE_BATCH = 64


def _blank_rounds(batch: int, nu: int, n_mu: int) -> dict:
    """The carry of `_locate_round` before its first call (a `fresh` call replaces it)."""
    f = lambda *shape: np.zeros((batch, *shape))
    i = lambda: np.zeros(batch, np.int64)
    b = lambda: np.zeros(batch, bool)
    core = dict(phase=i(), k=i(), fa=f(), ma=f(), fb=f(), mb=f(), corner=b(), est=f(), l1=f(), l2=f())
    core |= dict(sa=f(), ga=f(), wa=f(), sb=f(), gb=f(), wb=f(), side=i(), side2=i(), s=f(), u=f(nu), t=f(nu))
    core |= dict(mu=np.zeros((batch, n_mu), complex), g=f(), ok=b())
    return core | dict(wait=b(), pend=dict(s=f(), u=f(nu), t=f(nu), ok=b(), slope=f(), f=f()))


@eqx.filter_jit
def _locate_round(system, hb, u_a, u_b, kind, opts: _LocateOptions, ends: BracketEnds, carry, mu, fresh):
    """A round of the searches of a batch of brackets, one after the other in one program, with
    no Floquet propagator in it: each search runs until it is done or its next pass needs
    multipliers (`_search`), and then waits for them.

    `continuation` computes the multipliers of the waiting points with
    `_masked_multipliers`, the program that also computes the branch's, and passes them to
    the next round: one copy of the propagator for the whole branch, located points included
    (ch3 R = 16: the propagator is about 3.3k of the 5.6k lines of HLO the locator had with
    its own copy, and most of its compile).

    Every array of the arguments but `system` (frozen), `hb`, `fresh` and `carry` has a
    leading batch axis, `opts`'s included (each bracket its own `omega_tol` and
    `multipliers`). `carry`: the previous round's (`_blank_rounds` with ``fresh=True``, which
    starts every search); `mu` ``(batch, m)``: the multipliers of the points that wait. A slot
    whose `ends` are known and at one point is padding: it never runs, and its fields are zeros.

    **Returns:** ``(fields, iterations, carry, status, coeffs, omega)``: the `point_fields` of
    the slots that finished in this round (zeros for the others; a leading batch axis on every
    array), each slot's status (1 waits for multipliers, 2 finished in this round, else 0: the
    one array the caller reads back every round), and the full coefficients and Ω of the
    waiting slots' points (zeros for the others). The caller splits the fields on the host
    (NumPy views of one transfer per field): splitting them in the program instead (416 slices,
    one output buffer each) took 0.8 s of its 2.6 s compile.
    """
    shape = tuple(hb.unknown_shape(system))

    def one(a):
        u_a, u_b, kind, opts, ends, prev, mu_in = a
        init, evaluate, needs_mu, update = _search(system, hb, u_a, u_b, kind, opts, ends)
        nan_mu = jnp.full(n_multipliers(system), jnp.nan + 0j)
        init = init | dict(wait=jnp.asarray(False), pend=jax.tree.map(jnp.zeros_like, prev["pend"]))
        c = jax.tree.map(lambda x, y: jnp.where(fresh, x, y), init, prev)
        was_done = ~fresh & (c["phase"] == _DONE)
        resumed = update(c, c["pend"], mu_in) | dict(wait=jnp.asarray(False))
        c = jax.tree.map(lambda x, y: jnp.where(c["wait"], x, y), resumed, c)

        def body(c):
            x = evaluate(c)
            stop = c | dict(wait=jnp.asarray(True), pend=x)
            return jax.tree.map(lambda x, y: jnp.where(needs_mu(c), x, y), stop, update(c, x, nan_mu))

        out = jax.lax.while_loop(lambda c: (c["phase"] != _DONE) & ~c["wait"], body, c)
        u, mu, g, ok, k = _searched(out, kind, opts)
        finished = (out["phase"] == _DONE) & ~was_done

        def fields():
            return point_fields(hb, u, mu, g, ok, hb.full_coeffs(system, u[:-1].reshape(shape), u[-1]), opts.dof)

        zeros = lambda f: lambda: jax.tree.map(lambda s: jnp.zeros(s.shape, s.dtype), jax.eval_shape(f))
        record = jax.lax.cond(finished, fields, zeros(fields))
        pu = out["pend"]["u"]
        waiting_coeffs = lambda: hb.full_coeffs(system, pu[:-1].reshape(shape), pu[-1])
        coeffs = jax.lax.cond(out["wait"], waiting_coeffs, zeros(waiting_coeffs))
        status = jnp.where(out["wait"], 1, jnp.where(finished, 2, 0))
        return record, k, out, status, coeffs, jnp.where(out["wait"], pu[-1], 0.0)

    # Only the slots still searching run (all of them in the first round): a round after the
    # first, with a few period-doubling searches left among 64 slots, costs those alone.
    batch, nu, n_mu = kind.shape[0], u_a.shape[1], mu.shape[1]
    coeffs = jax.eval_shape(lambda: hb.full_coeffs(system, jnp.zeros(shape), jnp.ones(())))
    record = jax.eval_shape(
        lambda: point_fields(hb, jnp.zeros(nu), jnp.zeros(n_mu, complex), 0.0, True, jnp.zeros(coeffs.shape), opts.dof)
    )
    stacked = lambda s: jnp.zeros((batch, *s.shape), s.dtype)
    idle = (jnp.zeros(batch, int), stacked(coeffs), jnp.zeros(batch))
    # A padding slot (known ends at one point: no bracket) never runs: it is done, with zero
    # fields, from the first round (a short branch's call is mostly padding).
    pad = ends.known & jnp.all(u_a == u_b, axis=1)
    carry = carry | dict(phase=jnp.where(fresh & pad, _DONE, carry["phase"]))
    active = jnp.where(fresh, ~pad, carry["phase"] != _DONE)
    (rows,) = jnp.nonzero(active, size=batch, fill_value=0)
    init = (jax.tree.map(stacked, record), carry["k"], carry, *idle)

    def slot(i, out):  # dynamic slices and updates: a third of the HLO of gathers and scatters
        j = rows[i]
        take = lambda x: jax.lax.dynamic_index_in_dim(x, j, keepdims=False)
        res = one(jax.tree.map(take, (u_a, u_b, kind, opts, ends, carry, mu)))
        return jax.tree.map(lambda o, r: jax.lax.dynamic_update_index_in_dim(o, r.astype(o.dtype), j, 0), out, res)

    return jax.lax.fori_loop(0, jnp.sum(active), slot, init)


@eqx.filter_jit
def _masked_multipliers(system, hb, coeffs, omega, mask, n_steps: int):
    """`branch_multipliers` (rigid modes removed) of the points ``coeffs[j], omega[j]`` where
    `mask` ``(B,)`` holds, NaN elsewhere: ``(B, m)``, the masked points computed one after the
    other (none for the others). `system`: frozen. The program `continuation` computes every
    multiplier with, the branch's (`B` points at a time) and those its locator waits for."""
    b = mask.shape[0]
    (rows,) = jnp.nonzero(mask, size=b, fill_value=0)
    n = jnp.sum(mask)
    mu = branch_multipliers(system, hb, lambda k: coeffs[rows[k]], omega[rows], n, n_steps)
    out = jnp.full(mu.shape, jnp.nan + 0j)
    return out.at[jnp.where(jnp.arange(b) < n, rows, b)].set(mu, mode="drop")


def locate_options(
    hb,
    tol=1e-8,
    omega_tol=1e-9,
    stability=True,
    floquet_steps=None,
    dof=0,
    newton_steps=12,
    max_iterations=60,
    multipliers=True,
    batch: int | None = None,
) -> _LocateOptions:
    """The options of the compiled locator `_locate` (see [`hypoidjax.locate_bifurcation`][]);
    with `batch`, those of `batch` brackets for `_locate_round` (host arrays with a leading
    batch axis; `omega_tol` and `multipliers` may be given per bracket)."""
    if batch is None:
        put = device_array
    else:
        put = lambda x, dtype=float: np.broadcast_to(np.asarray(x, dtype), (batch,))
    return _LocateOptions(
        floquet_steps=floquet_steps or default_floquet_steps(hb),
        stability=stability,
        dof=dof,
        newton_steps=newton_steps,
        max_iterations=max_iterations,
        tol=put(tol),
        omega_tol=put(omega_tol),
        multipliers=put(multipliers, bool),
    )


def locate_bifurcation(
    system,
    hb,
    u_a,
    u_b,
    kind: str,
    *,
    tol: float = 1e-8,
    omega_tol: float = 1e-9,
    stability: bool = True,
    floquet_steps: int | None = None,
    dof: int = 0,
    newton_steps: int = 12,
    max_iterations: int = 60,
):
    """Locate the zero of test function `kind` between two branch points ``u = [x_flat, Ω]``.

    **Arguments:**

    - `system`, `hb`: the system and the discretisation of the branch.
    - `u_a`, `u_b`: neighbouring branch points ``(N + 1,)`` whose test functions differ in sign.
    - `kind`: ``"fold"``, ``"period-doubling"``, ``"neimark-sacker"`` or ``"peak"`` (zero of
      the RMS slope along the curve).
    - `tol`: corrector residual tolerance (max-norm); `omega_tol`: stop when the bracket's
      Ω-width is below this.
    - `stability`, `floquet_steps`: multipliers at the located point (needed for
      period-doubling and Neimark-Sacker).
    - `dof`: output DOF of the RMS.

    **Returns:** ``(u, multipliers, test value, converged, iterations)``.
    """
    if kind not in KINDS:
        raise ValueError(f"`locate_bifurcation(kind={kind!r})`: expected one of {KINDS}.")
    if kind in ("period-doubling", "neimark-sacker") and not stability:
        raise ValueError(f"`locate_bifurcation(kind={kind!r})` needs `stability=True` (multipliers).")
    opts = locate_options(hb, tol, omega_tol, stability, floquet_steps, dof, newton_steps, max_iterations)
    u_a, u_b = jnp.asarray(u_a, float), jnp.asarray(u_b, float)
    return _locate(system, hb, u_a, u_b, jnp.asarray(KINDS.index(kind)), opts)
