"""forcefit: force models of collective motion, fitted to tracked trajectories.

Trajectories (:mod:`forcefit.data`) become a design matrix of typed force terms
(:mod:`forcefit.terms`, each a formula on :mod:`forcefit.geometry`; :mod:`forcefit.library`),
whose non-negative coefficients are fitted with cvxpy and CLARABEL (:mod:`forcefit.regressors`,
:mod:`forcefit.model`), with zone radii fitted and trajectories matched with casadi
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

#: public name -> the module that defines it
_EXPORTS: dict[str, str] = {
    **dict.fromkeys(
        (
            "MissingDataWarning",
            "Trajectories",
            "TrajectorySet",
            "from_arrays",
            "read_csv",
            "read_idtracker",
            "read_tracker",
            "write_csv",
        ),
        "forcefit.data",
    ),
    **dict.fromkeys(
        ("ArrayGeometry", "Geometry", "NoSymbolicForm", "Scene", "zone_gate"), "forcefit.geometry"
    ),
    **dict.fromkeys(
        (
            "CentreAttraction",
            "DogRepulsion",
            "ForceTerm",
            "HerderRepulsion",
            "Inertia",
            "NeighbourAttraction",
            "NeighbourRepulsion",
            "StrombomRepulsion",
            "Synchronisation",
            "force_term",
        ),
        "forcefit.terms",
    ),
    **dict.fromkeys(("DesignMatrix", "ForceLibrary", "harem", "sheep"), "forcefit.library"),
    **dict.fromkeys(
        (
            "Arena",
            "CircularWall",
            "RectangularWall",
            "estimate_arena",
            "minimum_enclosing_circle",
            "plot_arena",
        ),
        "forcefit.arena",
    ),
    **dict.fromkeys(("ContiguousBlocks", "block_edges", "contiguous_blocks"), "forcefit.splitters"),
    **dict.fromkeys(
        ("BlockDesigns", "RadiusSearch", "held_out_errors", "nested_cross_validation"),
        "forcefit.search",
    ),
    **dict.fromkeys(
        (
            "NonNegativeElasticNet",
            "NonNegativeLasso",
            "NonNegativeLeastSquares",
            "NonNegativeRidge",
            "SolverError",
            "TimeVaryingCoefficients",
            "solve_many",
        ),
        "forcefit.regressors",
    ),
    **dict.fromkeys(
        ("ForceModel", "Rollout", "inactive_terms", "refine_heading", "simulate_models"),
        "forcefit.model",
    ),
    **dict.fromkeys(
        (
            "directional_error",
            "information_criteria",
            "mean_directional_error",
            "rollout_rmse",
            "velocity_r2",
        ),
        "forcefit.metrics",
    ),
    **dict.fromkeys(
        (
            "ablation",
            "bootstrap_coefficients",
            "compare_libraries",
            "cross_validate_model",
            "grid_search",
            "in_sample_criteria",
            "model_scorer",
        ),
        "forcefit.selection",
    ),
    **dict.fromkeys(
        (
            "RadiiFit",
            "TrajectoryMatch",
            "fit_radii",
            "library_radii",
            "match_trajectories",
            "radii_profile",
            "rollout_errors",
            "window_rmse",
            "with_radii",
        ),
        "forcefit.nonlinear",
    ),
    **dict.fromkeys(
        (
            "complete_pieces",
            "correct_drift",
            "fill_gaps",
            "lowpass",
            "moving_mask",
            "residual_cutoff",
            "to_body_lengths",
        ),
        "forcefit.preprocess",
    ),
    **dict.fromkeys(("load_harem", "zebrafish_path"), "forcefit.datasets"),
}

#: the submodules, importable as attributes of the package
_SUBMODULES = (
    "arena",
    "data",
    "datasets",
    "geometry",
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

