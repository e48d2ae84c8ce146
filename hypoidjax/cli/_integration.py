"""Time-integration options shared by ``sweep`` and ``simulate`` (the ``[integration]`` table)."""

from ._common import add_table_arguments, table_values


FLAGS = {
    "--solver": "solver",
    "--rtol": "rtol",
    "--atol": "atol",
    "--max-steps": "max_steps",
    "--samples": "samples_per_period",
    "--transient": "n_transient",
    "--record": "n_record",
}


def add_integration_arguments(p) -> None:
    add_table_arguments(
        p, "integration", FLAGS, "time integration (dimensionless time t̃; one excitation period is 2π/Ω)"
    )


def integration_settings(args, config) -> dict:
    """The integration options: command line over config over defaults."""
    return config.settings("integration", table_values(args, "integration"))


def integration_options(settings: dict):
    """`IntegrationOptions` from the resolved settings; a refused value names its option and key."""
    from .. import IntegrationOptions

    try:
        return IntegrationOptions(**settings)
    except ValueError as e:
        for flag, key in FLAGS.items():
            if f"({key}=" in str(e):
                raise ValueError(f"{flag} / config key 'integration.{key}': {e}") from None
        raise
