"""forcefit: force models of collective motion, fitted to tracked trajectories.

Trajectories (:mod:`forcefit.data`) become a design matrix of typed force terms
(:mod:`forcefit.terms`, each a formula on :mod:`forcefit.geometry`; :mod:`forcefit.library`),
whose non-negative coefficients are fitted with cvxpy and CLARABEL (:mod:`forcefit.regressors`,
:mod:`forcefit.model`), or interaction kernels learned as functions of distance
(:mod:`forcefit.kernels`), with zone radii fitted and trajectories matched with casadi
(:mod:`forcefit.nonlinear`), and judged by rollouts (:mod:`forcefit.metrics`,
:mod:`forcefit.selection`).

Arguments are checked with :mod:`forcefit.validation` (each error names the argument, what it
must be and what came), whose checkers dogsim, the studies and users' own terms share.

The public API is importable from the package itself (``from forcefit import ForceModel``) as
well as from its modules. Names are loaded on first use, so ``import forcefit`` (and
``import forcefit.terms``, which the simulator needs) does not import cvxpy or casadi.

>>> import forcefit
>>> forcefit.ForceModel is forcefit.model.ForceModel
True
"""

from __future__ import annotations

import importlib
from typing import Any

__version__ = "0.1.0"

#: the public API, by the module that defines it
_PUBLIC: dict[str, str] = {
    "forcefit.data": "Trajectories TrajectorySet from_arrays read_csv write_csv read_idtracker "
    "read_tracker MissingDataWarning",
    "forcefit.geometry": "Scene History Geometry ArrayGeometry NoSymbolicForm zone_gate",
    "forcefit.terms": "ForceTerm force_term Inertia HerderRepulsion DogRepulsion NeighbourRepulsion "
    "StrombomRepulsion NeighbourAttraction Synchronisation CentreAttraction",
    "forcefit.arena": "Arena CircularObstacle CircularWall RectangularWall estimate_arena minimum_enclosing_circle "
    "plot_arena",
    "forcefit.herding": "HerderTerm Collect Drive Chase herder_scene",
    "forcefit.library": "ForceLibrary DesignMatrix harem herder sheep",
    "forcefit.kernels": "Kernel KernelColumn KernelRegression KernelFit fit_kernels kernel_library "
    "kernel_zones plot_kernels",
    "forcefit.regressors": "NonNegativeLeastSquares NonNegativeRidge NonNegativeLasso "
    "NonNegativeElasticNet TimeVaryingCoefficients SolverError solve_many",
    "forcefit.model": "ForceModel Rollout simulate_models refine_heading inactive_terms",
    "forcefit.metrics": "directional_error mean_directional_error velocity_r2 rollout_rmse "
    "information_criteria",
    "forcefit.selection": "ablation bootstrap_coefficients compare_libraries cross_validate_model "
    "grid_search in_sample_criteria model_scorer",
    "forcefit.splitters": "ContiguousBlocks contiguous_blocks block_edges",
    "forcefit.forecast": "Forecast forecast_headings heading_errors turn_accuracy turn_labels "
    "wrap_angle horizon_frames",
    "forcefit.search": "RadiusSearch BlockDesigns nested_cross_validation held_out_errors",
    "forcefit.delays": "estimate_delays DelayFit delayable_terms with_delays",
    "forcefit.nonlinear": "fit_radii RadiiFit radii_profile library_radii with_radii "
    "match_trajectories TrajectoryMatch window_rmse rollout_errors fit_herder HerderFit herder_phases "
    "threshold_exponent residual_correlation_time",
    "forcefit.preprocess": "lowpass residual_cutoff fill_gaps complete_pieces correct_drift "
    "to_body_lengths moving_mask",
    "forcefit.datasets": "load_harem zebrafish_path",
}
#: public name -> the module that defines it
_EXPORTS: dict[str, str] = {name: module for module, names in _PUBLIC.items() for name in names.split()}

#: the submodules, importable as attributes of the package
_SUBMODULES = (
    "arena",
    "data",
    "datasets",
    "delays",
    "forecast",
    "geometry",
    "herding",
    "kernels",
    "library",
    "metrics",
    "model",
    "neighbours",
    "nonlinear",
    "preprocess",
    "regressors",
    "search",
    "selection",
    "splitters",
    "synthetic",
    "terms",
    "validation",
)

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        value = getattr(importlib.import_module(_EXPORTS[name]), name)
        globals()[name] = value
        return value
    if name in _SUBMODULES:
        return importlib.import_module(f"forcefit.{name}")
    raise AttributeError(f"module 'forcefit' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted({*globals(), *_EXPORTS, *_SUBMODULES})

