"""Interaction kernels: forces whose strength is a function of distance, learned from the tracks.

The typed terms of :mod:`forcefit.terms` assume zones (repulsion within 4 BL, attraction to 7);
a kernel assumes no shape. Its strength ``f(d)`` is a combination of basis functions of the
distance ``d`` on a grid of knots up to a maximum range (Lu, Zhong, Tang and Maggioni, PNAS
116:14424, 2019; the force maps of Katz et al. 2011), and ``f`` is fitted from the data with the
shape constraints the user chooses.

A :class:`Kernel` is one kind of interaction:

================  =======================================================================
kind              the column of basis function b (per focal agent)
================  =======================================================================
``"herder"``      ``phi_b(|x_i - H|) unit(x_i - H)``: away from the herder
``"neighbours"``  ``sum_j phi_b(d_ij) unit(x_i - x_j) / max(1, sum_j phi_b(d_ij))``: the
                  mean unit offset from the neighbours, weighted by the basis function
``"alignment"``   ``sum_j phi_b(d_ij) unit(v_j(t-1)) / max(1, sum_j phi_b(d_ij))``: the
                  neighbours' previous headings
``"centre"``      ``phi_b(|x_i - H|) unit(COM - x_i)``: towards the followers' centre of
                  mass, with a strength that is a function of the herder's distance (a
                  sheep attracted to the flock only while the dog is near, Strömbom's threat
                  response)
================  =======================================================================

so ``f > 0`` pushes away (repulsion) and ``f < 0`` pulls towards (attraction); for alignment
``f > 0`` turns the agent towards its neighbours' headings, for the centre ``f > 0`` pulls it
towards the centre. ``normalise="unit"`` scales a
neighbour sum to a unit vector (Strömbom's repulsion), ``"sum"`` leaves it a sum. The bases:

=============  ==========================================================================
basis          functions on knots ``k_0 < ... < k_m`` (``k_m`` the maximum range)
=============  ==========================================================================
``"hat"``      piecewise-linear hats centred on ``k_0 .. k_{m-1}``; ``f(k_b) = c_b`` and
               ``f(k_m) = 0``
``"bspline"``  cubic B-splines on the clamped knots, the last one dropped (``f(k_m) = 0``)
``"step"``     the indicator of each bin ``[k_b, k_{b+1})``: the typed terms' hard zones
=============  ==========================================================================

and ``f = 0`` outside ``[k_0, k_m)``. With ``bearing=True`` a kernel has two sets of columns, for
neighbours (or the herder) in front of the agent and behind it (the sign of the offset along
the agent's previous velocity).

Each basis function is an ordinary :class:`~forcefit.terms.ForceTerm` (a
:class:`KernelColumn`, named ``<kernel>_<b>`` or ``<kernel>_front_<b>``), so a kernel enters a
:class:`~forcefit.library.ForceLibrary` beside typed terms and walls, builds designs, and a
fitted kernel model rolls forward as a :class:`~forcefit.model.ForceModel`
(:meth:`KernelFit.model`). With the step basis and one bin per zone, the columns are the typed
terms' columns (``-attraction`` for an attraction bin).

:class:`KernelRegression` fits the columns (scikit-learn estimator, cvxpy and CLARABEL): least
squares plus ``smoothness`` times the squared second differences of each kernel's
coefficients, ``sparsity`` times their absolute values, sign constraints on distance ranges
(``signs={"neighbours": [(0, 4, "+"), (4, 7, "-")]}``), monotone ranges, and non-negative
coefficients for the typed columns. :func:`fit_kernels` chooses ``smoothness`` by grouped
cross-validation (instances held out), refits, and bootstraps the instances for bands; the
:class:`KernelFit` gives the kernels as a tidy table, a plot, and zones (:func:`kernel_zones`:
where each kernel changes sign and where it vanishes).

Examples
--------
A neighbour kernel on hats every 1 BL up to 8 BL beside typed inertia and herder repulsion,
fitted to synthetic mares, and read back as zones:

>>> from forcefit.kernels import Kernel, fit_kernels, kernel_library
>>> from forcefit.synthetic import harem
>>> from forcefit.terms import HerderRepulsion, Inertia
>>> data, truth = harem(n_instances=4, n_mares=4, seed=1, zone_width=0.0)
>>> neighbours = Kernel("neighbours", knots=range(0, 9))
>>> library = kernel_library([neighbours], typed=[Inertia(), HerderRepulsion()])
>>> library.names[:4]
('inertia', 'herder_repulsion', 'neighbours_0', 'neighbours_1')
>>> fit = fit_kernels(library.design(data), [neighbours], smoothness=[1e-3, 1e-2], cv=2, n_bootstrap=0)
>>> table = fit.table()
>>> list(table.columns)
['kernel', 'bearing', 'distance', 'value', 'lower', 'upper']
>>> sorted(fit.zones().columns)
['bearing', 'first_zone_ends', 'kernel', 'sign_change', 'tolerance', 'vanishes_beyond']
>>> model = fit.model(library)   # a ForceModel: rollouts, predictions
"""

from forcefit.kernels.basis import (
    BASES,
    KINDS,
    PENALTIES,
    Kernel,
    KernelColumn,
    basis_matrix,
    basis_size,
    check_knots,
    constraint_grid,
    difference_matrix,
    kernel_library,
)
from forcefit.kernels.fitting import (
    KernelFit,
    fit_kernels,
    heldout_rmse,
    kernel_zones,
    plot_kernels,
)
from forcefit.kernels.regression import KernelRegression

__all__ = [
    "BASES", "KINDS", "PENALTIES", "Kernel", "KernelColumn", "KernelFit",
    "KernelRegression", "basis_matrix", "basis_size", "check_knots", "constraint_grid", "difference_matrix",
    "fit_kernels", "heldout_rmse", "kernel_library", "kernel_zones", "plot_kernels",
]
