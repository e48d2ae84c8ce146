"""hypoidjax: differentiable nonlinear dynamics of drivelines with a hypoid gear pair."""

import importlib
import importlib.metadata
import os
from typing import TYPE_CHECKING


def _default_xla_flag(name: str, value: str, opt_out: str) -> None:
    """Append ``--name=value`` to XLA_FLAGS unless the environment variable `opt_out` is set
    (not "0") or XLA_FLAGS already names the flag."""
    flags = os.environ.get("XLA_FLAGS", "")
    if os.environ.get(opt_out, "") in ("", "0") and name not in flags:
        os.environ["XLA_FLAGS"] = f"{flags} --{name}={value}".strip()


# Single-threaded Eigen inside XLA's CPU operations: our operations are small (matrices of tens
# of rows), so the pool gains nothing. (It was first set against hangs of compiled loops whose
# cause was jaxlib's batched LAPACK kernels waiting on XLA's pool; see `_linalg`.)
# Takes effect when the CPU backend starts (the first computation); HYPOIDJAX_XLA_EIGEN_THREADS=1
# leaves XLA_FLAGS alone.
_default_xla_flag("xla_cpu_multi_thread_eigen", "false", "HYPOIDJAX_XLA_EIGEN_THREADS")


def _known_jaxlib(*releases: str) -> bool:
    """Whether the installed jaxlib is one of `releases` (``"major.minor"``), without importing it."""
    try:
        version = importlib.metadata.version("jaxlib")
    except importlib.metadata.PackageNotFoundError:
        return False
    return ".".join(version.split(".")[:2]) in releases


# XLA's elemental emitters instead of its newer fusion emitters on CPU: the same programs
# compile in 25-35 % less time (ch3 baseline branch, R = 16: 13.6 -> 8.8 s; the light rotor:
# 27 -> 18 s) and run as fast (benchmarks/bench_core.py). Only on the jaxlib releases where this
# was measured: an XLA flag a release does not know aborts the process.
# HYPOIDJAX_XLA_FUSION_EMITTERS=1, or the flag in XLA_FLAGS, leaves XLA's choice alone.
if _known_jaxlib("0.10"):
    _default_xla_flag("xla_cpu_use_fusion_emitters", "false", "HYPOIDJAX_XLA_FUSION_EMITTERS")

import jax  # noqa: E402


jax.config.update("jax_enable_x64", True)
# Synchronous dispatch on CPU: asynchronous dispatch of Python loops of jitted calls whose
# programs contain host callbacks (equinox's runtime checks) is known to deadlock
# (jax-ml/jax#25861). Our programs are large compiled loops, so nothing is lost. (The hang
# this was first set against had another cause, jaxlib's batched LAPACK kernels; see
# `_linalg`.) HYPOIDJAX_ASYNC_DISPATCH=1 keeps JAX's default; no effect once the CPU backend
# has started.
if os.environ.get("HYPOIDJAX_ASYNC_DISPATCH", "") in ("", "0"):
    jax.config.update("jax_cpu_enable_async_dispatch", False)

# Components (chapters 5-7)
from ._cache import cache_status as cache_status, enable_compilation_cache as enable_compilation_cache
from ._components.beam import (
    BeamModel as BeamModel,
    BeamSection as BeamSection,
    solid_section as solid_section,
    timoshenko_beam_element as timoshenko_beam_element,
    tube_section as tube_section,
    uniform_beam as uniform_beam,
)
from ._components.bearing import (
    RollingBearing as RollingBearing,
    iso_line_contact_constant as iso_line_contact_constant,
    table_bearing as table_bearing,
)

# Composition layer and the geared rotor (chapter 5)
from ._components.bodies import (
    Inertia as Inertia,
    LinearElement as LinearElement,
    RigidBody as RigidBody,
    TorsionalShaft as TorsionalShaft,
)
from ._components.craig_bampton import (
    CraigBamptonModel as CraigBamptonModel,
    craig_bampton as craig_bampton,
)
from ._components.housing import (
    HousingSubstructure as HousingSubstructure,
    couple_direct as couple_direct,
    couple_modal as couple_modal,
    coupling_transform as coupling_transform,
    modified_mode_shapes as modified_mode_shapes,
    rigid_body_interpolation as rigid_body_interpolation,
    rigid_body_matrix as rigid_body_matrix,
    table_6_2_example as table_6_2_example,
    table_6_2_matrices as table_6_2_matrices,
)
from ._components.housing_component import (
    FixedHousingExcitation as FixedHousingExcitation,
    HousingComponent as HousingComponent,
    HousingExcitation as HousingExcitation,
    HousingMount as HousingMount,
    housing_acceleration_harmonics as housing_acceleration_harmonics,
    housing_accelerations as housing_accelerations,
    housing_displacements as housing_displacements,
    modal_substructure as modal_substructure,
)
from ._components.mesh import MeshFlank as MeshFlank, MeshModel as MeshModel
from ._components.mesh_component import MeshComponent as MeshComponent
from ._components.mesh_synthesis import (
    ContactData as ContactData,
    MeshFrames as MeshFrames,
    flank_from_contact as flank_from_contact,
    load_contact_data as load_contact_data,
    mesh_from_contact_file as mesh_from_contact_file,
    save_contact_data as save_contact_data,
    spiral_bevel_mesh as spiral_bevel_mesh,
    synthesise as synthesise_contact,  # noqa: F401
)

# Modal identification, propeller shaft, shaft supports
from ._components.modal_id import (
    Identification as Identification,
    ModalModel as ModalModel,
    efrf_sdof as efrf_sdof,
    frf_error as frf_error,
    identify_modes as identify_modes,
    lsfd_residues as lsfd_residues,
    receptance as receptance,
    umpa_first_order as umpa_first_order,
)
from ._components.propshaft import (
    PINION_FROM_SHAFT as PINION_FROM_SHAFT,
    Propshaft as Propshaft,
    UniversalJoint as UniversalJoint,
    shaft_interface_to_pinion as shaft_interface_to_pinion,
    table_7_1_propshaft as table_7_1_propshaft,
)
from ._components.propshaft_component import JointComponent as JointComponent, PropshaftComponent as PropshaftComponent
from ._components.shaft import (
    ShaftBearingAssembly as ShaftBearingAssembly,
    shaft_assembly_example as shaft_assembly_example,
)
from ._components.supports import (
    Support as Support,
    TimeVaryingSupport as TimeVaryingSupport,
    support_from_assembly as support_from_assembly,
)
from ._fourier import FourierSeries as FourierSeries, fit_samples as fit_samples
from ._results import RESULTS as RESULTS, result_message as result_message
from ._solvers.analysis import (
    APERIODIC as APERIODIC,
    IMPACT_NAMES as IMPACT_NAMES,
    ResponseSummary as ResponseSummary,
    detect_period as detect_period,
    impact_class as impact_class,
    period_label as period_label,
    phase_plane as phase_plane,
    poincare_points as poincare_points,
    spectrum as spectrum,
    summarise as summarise,
    zero_one_test as zero_one_test,
)

# Solvers
from ._solvers.bifurcation import (
    BifurcationPoint as BifurcationPoint,
    fold_system as fold_system,
    locate_bifurcation as locate_bifurcation,
    period_doubling_system as period_doubling_system,
)
from ._solvers.condensed import (
    CondensedHarmonicBalance as CondensedHarmonicBalance,
)
from ._solvers.continuation import (
    BIFURCATION_LABELS as BIFURCATION_LABELS,
    Branch as Branch,
    BranchSegment as BranchSegment,
    continuation as continuation,
    timed_continuation as timed_continuation,
)
from ._solvers.floquet import (
    FloquetSolution as FloquetSolution,
    floquet as floquet,
    flow_monodromy as flow_monodromy,
    monodromy as monodromy,
    system_multipliers as system_multipliers,
)
from ._solvers.hbm import (
    HarmonicBalance as HarmonicBalance,
    HBMSolution as HBMSolution,
    default_samples as default_samples,
    signal_statistics as signal_statistics,
    solve_hbm as solve_hbm,
)
from ._solvers.observables import (
    branch_statistics as branch_statistics,
    observable_statistics as observable_statistics,
    record_statistics as record_statistics,
)
from ._system import (
    AbstractSystem as AbstractSystem,
    Duffing as Duffing,
    LinearStructure as LinearStructure,
    LinearSystem as LinearSystem,
    Mathieu as Mathieu,
)
from ._systems.assembly import (
    AbstractComponent as AbstractComponent,
    AbstractNonlinearComponent as AbstractNonlinearComponent,
    AbstractReducedComponent as AbstractReducedComponent,
    AbstractTimeVaryingComponent as AbstractTimeVaryingComponent,
    Assembly as Assembly,
    Scaling as Scaling,
)
from ._systems.builders import reduce_to_torsional as reduce_to_torsional
from ._systems.driveline_presets import (
    attach_excitation as attach_excitation,
    attach_housing as attach_housing,
    attach_propshaft as attach_propshaft,
    identified_housing as identified_housing,
    table_6_1_rotor as table_6_1_rotor,
    table_6_2_housing as table_6_2_housing,
    table_7_1_shaft_parts as table_7_1_shaft_parts,
)
from ._systems.geared_rotor import GearedRotor as GearedRotor, linear_modes as linear_modes
from ._systems.rotor_presets import rotor_from_config as rotor_from_config, table_5_1_rotor as table_5_1_rotor
from ._systems.torsional import (
    DimensionalScales as DimensionalScales,
    TorsionalGearPair as TorsionalGearPair,
    backlash as backlash,
)
from ._workflows.design import (
    DesignResult as DesignResult,
    Evaluation as Evaluation,
    band_peak_objective as band_peak_objective,
    differentiable_objective as differentiable_objective,
    grid_search as grid_search,
    optimise_design as optimise_design,
)
from ._workflows.distributed import (
    batch_mesh as batch_mesh,
    initialise_distributed as initialise_distributed,
    sharded_vmap as sharded_vmap,
)
from ._workflows.sensitivity import (
    PeriodicPoint as PeriodicPoint,
    bifurcation_point as bifurcation_point,
    bifurcation_system as bifurcation_system,
    branch_bifurcation_points as branch_bifurcation_points,
    implicit_unknowns as implicit_unknowns,
    peak_system as peak_system,
    resonance_peak as resonance_peak,
    response as response,
    sensitivities as sensitivities,
    sensitivity_report as sensitivity_report,
    sensitivity_rows as sensitivity_rows,
    signal_samples as signal_samples,
    solve_periodic as solve_periodic,
)
from .presets import PRESETS as PRESETS, preset as preset, preset_names as preset_names


# Time integration (diffrax) and the workflows built on it are imported on first use (PEP 562):
# diffrax's import is about 0.2 s of every process, and `hypoidjax frf` never integrates. The
# names are public all the same (``hypoidjax.steady_state``, ``from hypoidjax import SweepResult``);
# the block under TYPE_CHECKING lists them for type checkers and the API reference
# (tests/test_process_settings.py checks that it and `_LAZY` agree).
_LAZY = {
    "_solvers.integrate": (
        "IntegrationOptions",
        "LyapunovResult",
        "SteadyState",
        "lyapunov_exponent",
        "steady_state",
    ),
    "_workflows.batch": (
        "batched_continuation",
        "batched_solve_hbm",
        "batched_steady_state",
        "parameter_grid",
        "stack_systems",
        "unstack",
    ),
    "_workflows.existence": (
        "existence_map",
        "existence_point",
        "period2_branches",
    ),
    "_workflows.subharmonics": (
        "SubharmonicBranch",
        "branch_from_state",
        "embed_coeffs",
        "period_doubling_points",
        "subharmonic_content",
        "switch_at_period_doubling",
        "unstable_ranges",
    ),
    "_workflows.sweeps": (
        "SweepResult",
        "bifurcation_diagram",
        "class_changes",
        "frequency_grid",
        "sequential_sweep",
    ),
}
_LAZY_MODULE = {name: module for module, names in _LAZY.items() for name in names}

if TYPE_CHECKING:
    from ._solvers.integrate import (
        IntegrationOptions as IntegrationOptions,
        LyapunovResult as LyapunovResult,
        SteadyState as SteadyState,
        lyapunov_exponent as lyapunov_exponent,
        steady_state as steady_state,
    )
    from ._workflows.batch import (
        batched_continuation as batched_continuation,
        batched_solve_hbm as batched_solve_hbm,
        batched_steady_state as batched_steady_state,
        parameter_grid as parameter_grid,
        stack_systems as stack_systems,
        unstack as unstack,
    )
    from ._workflows.existence import (
        existence_map as existence_map,
        existence_point as existence_point,
        period2_branches as period2_branches,
    )
    from ._workflows.subharmonics import (
        SubharmonicBranch as SubharmonicBranch,
        branch_from_state as branch_from_state,
        embed_coeffs as embed_coeffs,
        period_doubling_points as period_doubling_points,
        subharmonic_content as subharmonic_content,
        switch_at_period_doubling as switch_at_period_doubling,
        unstable_ranges as unstable_ranges,
    )
    from ._workflows.sweeps import (
        SweepResult as SweepResult,
        bifurcation_diagram as bifurcation_diagram,
        class_changes as class_changes,
        frequency_grid as frequency_grid,
        sequential_sweep as sequential_sweep,
    )


def __getattr__(name: str):
    module = _LAZY_MODULE.get(name)
    if module is None:
        raise AttributeError(f"module 'hypoidjax' has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{module}", __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY_MODULE))


try:
    __version__ = importlib.metadata.version("hypoidjax")
except importlib.metadata.PackageNotFoundError:  # running from a source tree
    __version__ = "0.1.0"
