"""Test-suite configuration: float64, a non-interactive matplotlib, the `slow` marker, shared fixtures.

The default run (``python -m pytest``, see ``addopts`` in pyproject.toml) deselects the tests
marked ``slow``: those that take more than about 10 s on their own in the default run
(notebooks, quick studies, long integrations, large beam models), chosen so that the default
run stays within 5 minutes on 2 cores. ``python -m pytest -m slow`` runs them; ``.ci/run``
runs both. Mark a new expensive test with ``@pytest.mark.slow``; `SLOW` below marks the
existing ones by node id (measured with ``--durations``).
"""

import os


os.environ.setdefault("MPLBACKEND", "Agg")
# The CLI enables the persistent compilation cache at start; tests call the CLI in-process from
# several xdist workers at once, and a cache write from one worker aborted another (seen in
# the slow suite). The cache's own test turns it back on in a subprocess with its own folder.
os.environ.setdefault("HYPOIDJAX_NO_CACHE", "1")
# Synchronous CPU dispatch before jax starts its backend (hypoidjax's import sets it as well).
os.environ.setdefault("JAX_CPU_ENABLE_ASYNC_DISPATCH", "false")
# Single-threaded Eigen in XLA's CPU operations (hypoidjax's import sets it too; see there).
if "xla_cpu_multi_thread_eigen" not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " --xla_cpu_multi_thread_eigen=false").strip()

import gc  # noqa: E402

import jax  # noqa: E402
import pytest  # noqa: E402
from hypothesis import settings  # noqa: E402


jax.config.update("jax_enable_x64", True)

# Property tests: few examples, no per-example deadline (the first example compiles).
settings.register_profile("hypoidjax", max_examples=8, deadline=None, derandomize=True)
settings.load_profile("hypoidjax")


def _memory_maps() -> tuple[int, int]:
    """``(maps of this process, the kernel's limit vm.max_map_count)``; ``(0, 0)`` off Linux."""
    try:
        with open("/proc/self/maps") as f:
            n = sum(1 for _ in f)
        with open("/proc/sys/vm/max_map_count") as f:
            return n, int(f.read())
    except (OSError, ValueError):
        return 0, 0


@pytest.fixture(autouse=True)
def _release_compiled_programs():
    """After a test, drop JAX's compiled programs if the process holds half its memory-map limit.

    Every compiled XLA CPU program maps about 9 regions; a worker that runs many modules reached
    the default limit of 65530 and XLA's compiler then failed with "Cannot allocate memory"
    while memory was free. Clearing costs recompiles (of fixtures' programs too), so it is done
    only when needed.
    """
    yield
    n, limit = _memory_maps()
    if limit and n > limit // 2:
        jax.clear_caches()
        gc.collect()


#: Node ids (or prefixes up to a parametrisation, or whole files) of tests over about 10 s in the default run.
SLOW = (
    "tests/test_propshaft.py::test_craig_bampton_of_shaft_converges",
    "tests/test_propshaft.py::test_planes_identical_and_timoshenko_lower",
    "tests/test_propshaft.py::test_study_ch7_propshaft_modes",
    "tests/test_propshaft.py::test_euler_bernoulli_closed_forms",
    "tests/test_propshaft.py::test_joint_forces_moments_and_energy",
    "tests/test_housing.py::test_study_ch6_housing_identification",
    "tests/test_shaft.py::test_unit_loads_equal_guyan_and_spin_row",
    "tests/test_shaft.py::test_presets_and_bad_input",
    "tests/test_shaft.py::test_varies_over_roller_pass_and_periodic",
    "tests/test_sweeps.py::test_sharded_bifurcation_diagram_on_two_cpu_devices",
    "tests/test_sweeps.py::test_chunked_sweep_equals_single_scan",
    "tests/test_sweeps.py::test_gear_pair_hysteresis_up_down",
    "tests/test_sweeps.py::test_duffing_hysteresis_up_down",
    "tests/test_validation.py::test_failed_corrector_ends_branch_with_code_and_keeps_points",
    "tests/test_hbm_vs_ni.py::test_subharmonic_hbm_matches_ni",
    "tests/test_continuation.py::test_stored_programs_skip_the_trace_and_give_the_same_branch",
    "tests/test_core.py::test_text_turning_points_belong_to_the_half_load_case",
    "tests/test_core.py::test_harmonic_count_convergence",
    "tests/test_core.py::test_autodiff_jacobian_matches_finite_differences",
    "tests/test_assembly.py::test_time_varying_support_is_exact_condensation_and_averages_to_the_time_invariant_one",
    "tests/test_condensed.py::test_condensed_equals_full_solution[driveline-1.3]",
    "tests/test_condensed.py::test_condensed_jacobian_matches_finite_differences[driveline-1.7]",
    "tests/test_beam.py::test_stepped_and_differentiable",
    "tests/test_beam.py::test_bending_frequencies_closed_form",
    "tests/test_driveline.py::test_detached_propshaft_is_the_bare_rotor",
    "tests/test_properties.py::test_time_shift_gives_the_shifted_solution",
    "tests/test_fast_ni.py::test_duffing_sweep_matches_adaptive_and_batched_matches_single",
    "tests/test_core.py::test_structured_jacobian_equals_autodiff_of_residual",
    "tests/test_bifurcation.py::test_fold_system_vanishes_at_the_located_fold_and_newton_on_it_agrees",
    "tests/test_sensitivity.py::test_fixed_omega_pair_every_leaf[rms]",
    "tests/test_properties.py::test_residual_on_a_finer_grid_stays_small",
    "tests/test_properties.py::test_gear_pair_in_contact_is_linear",
    "tests/test_hbm_vs_ni.py::test_period1_hbm_matches_ni_within_1_percent",
    "tests/test_bifurcation.py::test_mathieu_period_doubling_boundaries",
    "tests/test_sensitivity.py::test_fixed_omega_pair_every_leaf[max]",
    "tests/test_condensed.py::test_condensed_equals_full_solution[driveline-2.2]",
    "tests/test_configs.py::test_example_quick_frf_run[baseline]",
    "tests/test_subharmonics.py",  # the whole file: its period-2 branch fixtures take 50 s
    "tests/test_cli_rotor.py::test_rotor_sweep_writes_si_columns_and_resumes_after_an_interrupt",
    "tests/test_core.py::test_floquet_with_switch_splitting_matches_the_exact_flow_map",
    "tests/test_continuation.py::test_compilation_cache_is_written_then_reused_or_says_why_not",
    "tests/test_condensed.py::test_condensed_equals_full_solution[chain-0.9]",
    "tests/test_condensed.py::test_condensed_jacobian_matches_finite_differences[chain-1.3]",
    "tests/test_fast_ni.py::test_three_dof_clearance_chain_against_reference",
    "tests/test_mesh.py::test_reduction_same_frequency_and_static_deflection",
    # 14-50 s each in the default run of 2026-12-17 (400 s in all on 2 cores):
    "tests/test_sensitivity.py::test_fixed_omega_pair_every_leaf[mean]",
    "tests/test_configs.py::test_example_quick_frf_run[design_damping]",
    "tests/test_geared_rotor.py::test_structure_identity_at_random_states[light]",
    "tests/test_condensed.py::test_rigid_mode_gauge",
    "tests/test_condensed.py::test_condensed_equals_full_solution[chain-1.6]",
    "tests/test_craig_bampton.py::test_beam_reduction_converges_to_full_beam",
    # 11-15 s each in the next run (289 s in all, at optimisation level 0):
    "tests/test_condensed.py::test_structure_reproduces_force",
    "tests/test_fast_ni.py::test_gear_pair_against_event_restarted_reference[baseline-0.95]",
    "tests/test_integrate.py::test_accuracy_against_event_restarted_reference[baseline]",
    # 10-22 s each in the default run of 2026-12-21 on a slower machine (599 s of test time,
    # 266-328 s wall on 2 cores): the default run keeps one variant where there were two.
    "tests/test_geared_rotor.py::test_structure_identity_at_random_states[heavy_tv]",
    "tests/test_configs.py::test_example_quick_frf_run[heavy_load]",
    "tests/test_integrate.py::test_accuracy_against_event_restarted_reference[asymmetric]",
    "tests/test_fast_ni.py::test_gear_pair_against_event_restarted_reference[asymmetric-0.95]",
    "tests/test_core.py::test_gauss_states_from_the_grid_equal_the_trigonometric_basis",
    "tests/test_process_settings.py::test_the_emitter_flag_is_set_accepted_and_can_be_left_out",
    "tests/test_craig_bampton.py::test_reduced_frequency_is_differentiable",
    "tests/test_driveline.py::test_joint_matrices_follow_eqs_7_15_7_16_in_the_package_frame",
    "tests/test_cli_analysis.py::test_simulate_writes_summary_and_figures",
    "tests/test_configs.py::test_example_quick_frf_run[sweep_up]",
    # 6.5-10 s each, programs of their own (a fresh environment took 304 s with the above):
    "tests/test_integrate.py::test_lyapunov_ueda_chaos_positive",
    "tests/test_core.py::test_a_switch_grazing_inside_one_grid_step_is_found_twice",
    "tests/test_propshaft.py::test_table_7_1_fifth_bending_reading",
    "tests/test_integrate.py::test_vmap_over_omega_and_y0_matches_single_calls",
    "tests/test_core.py::test_more_crossings_than_the_cap_are_reported_unresolved[False]",
    "tests/test_condensed.py::test_k0_paths_unchanged",
    "tests/test_beam.py::test_euler_bernoulli_limit",
)


def pytest_configure(config):
    """The default run compiles XLA's programs at LLVM optimisation level 0.

    Its time is mostly XLA compiling programs that run for milliseconds: level 0 takes about
    20 % less CPU (test_core + test_integrate: 154 -> 130 s, test_bifurcation: 52 -> 38 s) and
    leaves the results as they are (no fast-math either way). Programs run slower at level 0
    (the ch3 branch solve 1.0 -> 2.6 s), so a run that selects the slow tests (long
    integrations, studies) keeps XLA's default. Set before the first computation creates the
    CPU client, which reads the flags; HYPOIDJAX_TEST_OPT_LEVEL overrides the level.
    """
    flags = os.environ.get("XLA_FLAGS", "")
    if "xla_backend_optimization_level" in flags:
        return
    level = os.environ.get("HYPOIDJAX_TEST_OPT_LEVEL")
    if level is None and (config.getoption("markexpr", "") or "").strip() == "not slow":
        level = "0"
    if level is not None:
        os.environ["XLA_FLAGS"] = f"{flags} --xla_backend_optimization_level={level}".strip()


def pytest_collection_modifyitems(config, items):
    slow = pytest.mark.slow
    for item in items:
        nodeid = item.nodeid.split("[", 1)[0]
        if nodeid in SLOW or item.nodeid in SLOW or item.nodeid.split("::", 1)[0] in SLOW:
            item.add_marker(slow)


@pytest.fixture(scope="session")
def baseline_pair():
    """The Table 3.1 baseline (`hypoidjax.preset("ch3-baseline")`)."""
    import hypoidjax as hj

    return hj.preset("ch3-baseline")


@pytest.fixture(scope="session")
def baseline_branch_r8(baseline_pair):
    """Period-1 branch of the baseline, Ω 0.2 → 2.5, R = 8 with stability (compiled once per session)."""
    import hypoidjax as hj

    return hj.continuation(baseline_pair, 0.2, 2.5, harmonics=8)
