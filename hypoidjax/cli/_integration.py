"""Time-integration options shared by ``sweep`` and ``simulate``."""


def add_integration_arguments(p) -> None:
    g = p.add_argument_group("time integration (dimensionless time t̃; one excitation period is 2π/Ω)")
    g.add_argument("--transient", type=int, default=300, help="discarded excitation periods per Ω (default 300)")
    g.add_argument("--record", type=int, default=48, help="recorded excitation periods per Ω (default 48)")
    g.add_argument("--samples", type=int, default=64, help="samples per excitation period (default 64)")
    g.add_argument("--rtol", type=float, default=1e-9, help="integrator relative tolerance (default 1e-9)")
    g.add_argument("--atol", type=float, default=None, help="integrator absolute tolerance (default: = --rtol)")


def integration_kwargs(args) -> dict:
    """Keyword arguments of `steady_state` / `sequential_sweep` from the parsed options."""
    return dict(
        n_transient=args.transient,
        n_record=args.record,
        samples_per_period=args.samples,
        rtol=args.rtol,
        atol=args.rtol if args.atol is None else args.atol,
    )
