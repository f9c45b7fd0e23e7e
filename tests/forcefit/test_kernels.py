"""Interaction kernels: columns, the constrained fit, zones, and bad input."""

from __future__ import annotations

import numpy as np
import pytest

from forcefit.kernels import (
    PENALTIES,
    Kernel,
    KernelRegression,
    basis_matrix,
    constraint_grid,
    fit_kernels,
    kernel_library,
    kernel_zones,
)
from forcefit.library import ForceLibrary
from forcefit.library import harem as harem_library
from forcefit.library import sheep as sheep_library
from forcefit.synthetic import harem
from forcefit.terms import CentreAttraction, Inertia, Scene


@pytest.fixture(scope="module")
def mares():
    data, truth = harem(n_instances=3, n_mares=4, durations=[6.0, 6.0, 6.0], seed=3, zone_width=0.0)
    return data, truth


def test_step_kernels_with_one_knot_per_zone_reproduce_the_typed_columns_exactly(mares):
    data, _ = mares
    typed = harem_library().design(data)
    neighbours = Kernel("neighbours", [0, 4, 7], basis="step")
    herder = Kernel("herder", [0, 9], basis="step")
    kernels = kernel_library([herder, neighbours], typed=[Inertia()]).design(data)
    names = list(typed.feature_names)
    assert np.array_equal(kernels.X[:, 1], typed.X[:, names.index("herder_repulsion")])
    assert np.array_equal(kernels.X[:, 2], typed.X[:, names.index("repulsion")])
    assert np.array_equal(kernels.X[:, 3], -typed.X[:, names.index("attraction")])


def test_step_kernels_reproduce_stromboms_unit_repulsion_and_the_dog():
    rng = np.random.default_rng(0)
    positions = rng.uniform(0, 6, (5, 7, 2))
    scene = Scene(positions, rng.normal(size=(5, 7, 2)), herder=rng.uniform(-70, 10, (5, 2)))
    typed = sheep_library().compute(scene)
    rep = Kernel("neighbours", [0, 2], basis="step", normalise="unit")
    dog = Kernel("herder", [0, 65], basis="step")
    lib = kernel_library([rep, dog])
    assert np.array_equal(lib.compute(Scene(*_args(scene))), typed[..., 2:])


def _args(scene):
    return scene.positions, scene.previous_velocity, scene.herder


def test_bases_partition_and_vanish_at_the_maximum_range():
    d = np.linspace(0, 7.999, 50)
    for basis in ("hat", "bspline", "step"):
        B = basis_matrix(d, [0, 2, 4, 8], basis)
        assert (B >= -1e-12).all()
        assert np.allclose(basis_matrix([8.0, 9.0], [0, 2, 4, 8], basis), 0.0)
    hat = basis_matrix([0.0, 1.0, 2.0, 3.0], [0, 2, 4, 8], "hat")
    assert np.allclose(hat, [[1, 0, 0], [0.5, 0.5, 0], [0, 1, 0], [0, 0.5, 0.5]])


def test_front_and_back_columns_add_up_to_the_whole():
    rng = np.random.default_rng(1)
    scene = Scene(rng.uniform(0, 5, (4, 6, 2)), rng.normal(size=(4, 6, 2)))
    whole = kernel_library([Kernel("neighbours", [0, 2, 6], normalise="sum")]).compute(scene)
    split = kernel_library(
        [Kernel("neighbours", [0, 2, 6], normalise="sum", bearing=True)]
    ).compute(scene)
    assert np.allclose(split[..., :2] + split[..., 2:], whole)


def _planted(mares, noise=0.02, seed=0):
    """Velocities generated from a planted neighbour kernel (and inertia) on the mares' scenes."""
    data, _ = mares
    kernel = Kernel("neighbours", np.arange(0, 9.0, 1.0))
    library = kernel_library([kernel], typed=[Inertia(), CentreAttraction()])
    design = library.design(data)
    planted = np.array([0.6, 0.5, 0.4, 0.2, -0.1, -0.2, -0.15, -0.05])
    truth = np.concatenate([[1.0, 0.1], planted])
    rng = np.random.default_rng(seed)
    y = design.X @ truth + noise * rng.normal(size=design.n_rows)
    return kernel, library, design, y, planted


def test_a_planted_kernel_is_recovered(mares):
    kernel, _library, design, y, planted = _planted(mares)
    reg = KernelRegression([kernel], design.feature_names, smoothness=1e-6).fit(design.X, y)
    assert np.abs(reg.kernel_coef_[("neighbours", "all")] - planted).max() < 0.05
    assert reg.coef_[0] == pytest.approx(1.0, abs=0.02)
    zones = kernel_zones(
        np.linspace(0, 8, 161),
        kernel.evaluate(reg.kernel_coef_[("neighbours", "all")], np.linspace(0, 8, 161)),
    )
    assert zones["sign_change"] == pytest.approx(3 + 2 / 3, abs=0.25)


def test_constraints_hold_in_the_fitted_values(mares):
    kernel, _library, design, y, _ = _planted(mares, noise=0.5)
    signs = {"neighbours": [(0, 3, "+"), (5, 8, "-")]}
    monotone = {"neighbours": [(0, 4, "decreasing")]}
    reg = KernelRegression(
        [kernel], design.feature_names, smoothness=1e-3, signs=signs, monotone=monotone
    )
    reg.fit(design.X, y)
    grid = constraint_grid(kernel.knots, kernel.basis)
    values = kernel.evaluate(reg.kernel_coef_[("neighbours", "all")], grid)
    tol = 1e-7
    assert (values[grid <= 3] >= -tol).all() and (values[(grid >= 5) & (grid <= 8)] <= tol).all()
    assert (np.diff(values[grid <= 4]) <= tol).all()
    assert (reg.coef_[:2] >= 0).all()  # typed columns stay non-negative


def test_fit_kernels_chooses_smoothness_and_gives_bands_zones_and_a_model(mares):
    kernel, library, design, y, _ = _planted(mares, noise=0.1)
    design = type(design)(**{**design.__dict__, "y": y, "_groups": {}})
    fit = fit_kernels(design, [kernel], smoothness=[1e-4, 1e-1], cv=3, n_bootstrap=5, seed=0)
    assert list(fit.cv_scores["smoothness"]) == [1e-4, 1e-1]
    table = fit.table(50)
    assert (table["lower"] <= table["upper"] + 1e-12).all()
    zones = fit.zones()
    assert zones.loc[0, "sign_change"] == pytest.approx(3.67, abs=0.5)
    model = fit.model(library)
    assert np.allclose(model.coef_[0], fit.regressor.coef_)


def test_bad_input_gets_clear_errors(mares):
    with pytest.raises(ValueError, match="knots must be strictly increasing.*4 is followed by 3"):
        Kernel("neighbours", [0, 4, 3])
    with pytest.raises(ValueError, match="kind must be one of"):
        Kernel("wall", [0, 1])
    data, _ = mares
    far = Kernel("neighbours", np.arange(0, 200.0, 10.0))
    design = kernel_library([far], typed=[Inertia()]).design(data)
    with pytest.raises(ValueError, match="maximum range of kernel 'neighbours'.*no pair reaches"):
        fit_kernels(design, [far], smoothness=1.0, n_bootstrap=0)
    near = Kernel("neighbours", [0, 2, 4])
    design = kernel_library([near], typed=[Inertia()]).design(data)
    reg = KernelRegression([near], design.feature_names, signs={"herder": [(0, 9, "+")]})
    with pytest.raises(
        ValueError, match="signs names the kernel 'herder', which is not among the kernels"
    ):
        reg.fit(design.X, design.y)
    with pytest.raises(ValueError, match="direction must be one of"):
        KernelRegression([near], design.feature_names, signs={"neighbours": [(0, 2, "up")]}).fit(
            design.X, design.y
        )


def test_the_cosine_loss_keeps_its_sign_bounds_and_needs_a_heading_design(mares):
    data, _ = mares
    kernel = Kernel("neighbours", np.arange(0, 9.0, 1.0))
    library = kernel_library([kernel], typed=[Inertia(), CentreAttraction()])
    design = library.design(data, "heading")
    signs = {"neighbours": [(0, 3, "+"), (5, 8, "-")]}
    fit = fit_kernels(
        design,
        [kernel],
        smoothness=1e-3,
        signs=signs,
        loss="cosine",
        library=library,
        n_bootstrap=0,
    )
    assert fit.regressor.loss_ == "cosine"
    values = fit.regressor.kernel_coef_[("neighbours", "all")]  # hats: the values at the knots
    assert (values[:4] >= 0).all() and (values[5:] <= 0).all()
    assert fit.typed_coef["centre_attraction"] >= 0
    with pytest.raises(ValueError, match="loss='cosine' needs a heading design"):
        fit_kernels(library.design(data), [kernel], smoothness=1.0, loss="cosine", library=library)


def _planted_step(basis, edge=4.3, n=3000, seed=0):
    """A herder kernel of 1 within ``edge`` and 0 beyond, observed through its columns, with noise."""
    rng = np.random.default_rng(seed)
    kernel = Kernel("herder", np.arange(0.0, 8.0 + 1e-9, 0.5), basis=basis)
    d = rng.uniform(0.0, 8.0, n)
    side = rng.choice([-1.0, 1.0], n)  # the sign of the feature (one axis of unit(x_i - H))
    X = basis_matrix(d, kernel.knots, basis) * side[:, None]
    y = side * np.where(d < edge, 1.0, 0.0) + rng.normal(0.0, 0.3, n)
    return kernel, X, y, edge


@pytest.mark.parametrize("basis", ["hat", "step"])
def test_total_variation_recovers_a_hard_edge_within_one_knot_without_ringing(basis):
    kernel, X, y, edge = _planted_step(basis)
    signs = {"herder": [(0.0, 4.0, "+")]}
    grid = np.linspace(0.0, 7.999, 400)
    tails = {}
    for penalty in ("total_variation", "second_difference"):
        reg = KernelRegression([kernel], smoothness=1e-3, penalty=penalty, signs=signs).fit(X, y)
        f = kernel.evaluate(reg.kernel_coef_[("herder", "all")], grid)
        assert (f[grid <= 4.0] >= -1e-7).all()  # the sign constraint holds
        tails[penalty] = np.abs(f[grid > edge + 0.5]).max()
        if penalty == "total_variation":
            zones = kernel_zones(grid, f, 0.1)
            assert abs(zones["vanishes_beyond"] - edge) <= 0.5
    # past the edge, the total variation leaves less of a tail than the squared second differences
    assert tails["total_variation"] < tails["second_difference"]


def test_fit_kernels_chooses_the_penalty_and_its_strength_by_cross_validation(mares):
    data, _ = mares
    kernel = Kernel("neighbours", np.arange(0, 9.0, 1.0), basis="step")
    design = kernel_library([kernel], typed=[Inertia()]).design(data)
    fit = fit_kernels(
        design,
        [kernel],
        smoothness={"second_difference": [1e-3], "total_variation": [1e-4, 1e-3]},
        cv=3,
        n_bootstrap=0,
    )
    assert list(fit.cv_scores["penalty"]) == ["second_difference"] + ["total_variation"] * 2
    best = fit.cv_scores.loc[fit.cv_scores["mse"].idxmin()]
    assert (fit.penalty, fit.smoothness) == (best["penalty"], best["smoothness"])
    both = fit_kernels(design, [kernel], smoothness=[1e-3], penalty=PENALTIES, cv=3, n_bootstrap=0)
    assert list(both.cv_scores["penalty"]) == list(PENALTIES)
    with pytest.raises(ValueError, match="penalty must be one of"):
        fit_kernels(design, [kernel], smoothness=1e-3, penalty="lasso", n_bootstrap=0)
    with pytest.raises(ValueError, match="penalty must be one of"):
        KernelRegression([kernel], design.feature_names, penalty="l2").fit(design.X, design.y)


def test_the_cosine_loss_takes_the_total_variation_and_keeps_its_bounds(mares):
    data, _ = mares
    kernel = Kernel("neighbours", np.arange(0, 9.0, 1.0), basis="step")
    library = kernel_library([kernel], typed=[Inertia()])
    design = library.design(data, "heading")
    signs = {"neighbours": [(0, 3, "+"), (5, 8, "-")]}
    fit = fit_kernels(
        design,
        [kernel],
        smoothness=1e-3,
        penalty="total_variation",
        signs=signs,
        loss="cosine",
        library=library,
        n_bootstrap=0,
    )
    values = fit.regressor.kernel_coef_[("neighbours", "all")]
    assert fit.penalty == "total_variation" and fit.regressor.loss_ == "cosine"
    assert (values[:4] >= 0).all() and (values[5:] <= 0).all()


def test_a_centre_kernel_is_the_centre_attraction_weighted_by_the_herder_distance():
    rng = np.random.default_rng(1)
    positions = rng.uniform(0, 20, (4, 6, 2))
    herder = rng.uniform(-40, 30, (4, 2))
    scene = Scene(positions, rng.normal(size=(4, 6, 2)), herder=herder)
    kernel = Kernel("centre", [0, 30, 90], basis="step")
    features = kernel_library([kernel]).compute(scene)  # (batch, agent, xy, column)
    unit = ForceLibrary([CentreAttraction()]).compute(scene)[..., 0]
    distance = np.linalg.norm(positions - herder[:, None, :], axis=-1)
    assert np.allclose(features[..., 0], unit * (distance < 30)[..., None])
    assert np.allclose(features[..., 1], unit * ((distance >= 30) & (distance < 90))[..., None])
    assert kernel.terms[0].requires_herder
