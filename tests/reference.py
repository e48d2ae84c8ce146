"""Independent reference integrations for the tests (scipy, NumPy in and out)."""

import numpy as np
from scipy.integrate import solve_ivp


def scipy_reference(fun, y0, t_eval, *, switches=(), rtol=1e-12, atol=1e-12, method="DOP853"):
    """Tight-tolerance reference solution with `scipy.integrate.solve_ivp`, restarted at switches.

    The integration is stopped at every crossing of a switching surface ``y[i] = value`` (an
    event, located to machine precision) and restarted there, so no step straddles a kink or
    a jump of the vector field. Used to measure the accuracy of `hypoidjax.steady_state`.

    **Arguments:**

    - `fun`: ``fun(t, y) -> dy/dt`` on NumPy arrays.
    - `y0`: initial state at ``t_eval[0]``.
    - `t_eval`: increasing output times.
    - `switches`: ``(index, value)`` pairs (the surfaces ``y[index] = value``) or callables
      ``g(y)`` (the surfaces ``g(y) = 0``).
    - `rtol`, `atol`, `method`: passed to `solve_ivp`.

    **Returns:** ``(ys, n_events)``: states at `t_eval` (``len(t_eval) x len(y0)``) and the
    number of switch crossings met.
    """

    def event(sw):
        e = (lambda t, y: sw(y)) if callable(sw) else (lambda t, y: y[sw[0]] - sw[1])
        e.terminal = True
        return e

    events = [event(sw) for sw in switches]
    t_eval = np.asarray(t_eval, float)
    t, y = float(t_eval[0]), np.asarray(y0, float)
    out = [y]
    n_events = 0
    k = 1
    while k < len(t_eval):
        sol = solve_ivp(
            fun, (t, t_eval[-1]), y, method=method, rtol=rtol, atol=atol, events=events or None, dense_output=True
        )
        if not sol.success:
            raise RuntimeError(f"scipy reference failed at t={t}: {sol.message}")
        t_stop = sol.t[-1]
        while k < len(t_eval) and t_eval[k] <= t_stop:
            out.append(sol.sol(t_eval[k]))
            k += 1
        if sol.status == 1:  # an event: restart just past the surface
            n_events += 1
            t, y = t_stop, sol.y[:, -1]
            # Step over the surface so the restart does not re-detect it at t.
            dt = 1e-13 * max(1.0, abs(t))
            y = y + dt * np.asarray(fun(t, y))
            t = t + dt
        else:
            break
    return np.stack(out), n_events
