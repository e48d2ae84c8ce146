"""Result codes of hypoidjax solvers (extend optimistix's)."""

import optimistix as optx


class RESULTS(optx.RESULTS):  # pyright: ignore[reportGeneralTypeIssues]
    """Result codes. Items are messages; compare with ``sol.result == RESULTS.successful``."""

    continuation_step_too_small = (
        "The continuation corrector failed even at the minimum step size; the branch ends at the last converged point."
    )
    max_branch_points = "The branch buffer is full before the end of the frequency range."
    left_range = "The branch left the frequency range."
    start_failed = "Newton did not converge at the starting frequency."
