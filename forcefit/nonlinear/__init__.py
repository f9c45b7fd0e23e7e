"""Nonlinear fits with casadi and IPOPT: zone radii with the coefficients, trajectory matching.

The linear fits of :mod:`forcefit.model` take the zone radii as given and match one-step
velocities. This package removes both limits, with the terms' own formulas
(:meth:`forcefit.terms.ForceTerm.forces`) evaluated on casadi expressions
(:mod:`forcefit.nonlinear.symbolic`):

- :mod:`forcefit.nonlinear.radii`: :func:`fit_radii` (velocity matching with the radii free),
  :func:`radii_profile`, :func:`radii_design`, :func:`library_radii`, :func:`with_radii`,
  :func:`residual_correlation_time` (of the profile intervals);
- :mod:`forcefit.nonlinear.herder`: :func:`fit_herder` (a herder's switch threshold and
  offsets with its coefficients), :func:`herder_phases`, :func:`threshold_exponent`;
- :mod:`forcefit.nonlinear.matching`: :func:`match_trajectories` (multiple shooting from a
  velocity fit), :func:`window_rmse`, :func:`rollout_errors`, :func:`rollout_features`.

Every radius of a term with such a formula takes part, built-in or written with
:func:`forcefit.terms.force_term`; a term that only numpy can compute keeps its radii in the
radius fit (with a warning) and cannot be rolled in trajectory matching.
"""

from forcefit.nonlinear.herder import HerderFit, fit_herder, herder_phases, threshold_exponent
from forcefit.nonlinear.intervals import residual_correlation_time
from forcefit.nonlinear.matching import (
    TrajectoryMatch,
    match_trajectories,
    rollout_errors,
    rollout_features,
    window_rmse,
)
from forcefit.nonlinear.radii import (
    CONVERGED,
    RadiiFit,
    fit_radii,
    library_radii,
    radii_design,
    radii_profile,
    with_radii,
)
from forcefit.nonlinear.symbolic import DEFAULT_BOUNDS

__all__ = [
    "CONVERGED",
    "DEFAULT_BOUNDS",
    "HerderFit",
    "RadiiFit",
    "TrajectoryMatch",
    "fit_herder",
    "fit_radii",
    "herder_phases",
    "library_radii",
    "match_trajectories",
    "radii_design",
    "radii_profile",
    "residual_correlation_time",
    "rollout_errors",
    "rollout_features",
    "threshold_exponent",
    "window_rmse",
    "with_radii",
]
