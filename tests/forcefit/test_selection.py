import pickle

import numpy as np
import pandas as pd
import pytest
from joblib import parallel_config
from sklearn.base import clone
from sklearn.model_selection import GridSearchCV, GroupKFold, LeaveOneGroupOut

from forcefit.data import TrajectorySet
from forcefit.library import ForceLibrary
from forcefit.metrics import information_criteria
from forcefit.model import ForceModel
from forcefit.regressors import NonNegativeLeastSquares, NonNegativeRidge
from forcefit.selection import (
    _EvaluateTask,
    _WeightedFit,
    ablation,
    bootstrap_coefficients,
    compare_libraries,
    cross_validate_model,
    grid_search,
    in_sample_criteria,
    instance_labels,
    model_scorer,
    rollout_rmse_scorer,
    tie_parameters,
)
from forcefit.synthetic import harem as synthetic_harem
from forcefit.terms import Inertia

TIED = {"library__attraction__inner": "library__repulsion__radius"}


@pytest.fixture(scope="module")
def small_harem():
    """Four 6 s instances of the synthetic harem (measurement noise, smoothing): the truth is
    the six-term library with 1 BL soft edges and repulsion radius 4 BL."""
    return synthetic_harem(n_instances=4, seed=2, durations=[6.0] * 4)


@pytest.fixture(scope="module")
def clean_harem():
    """Six instances without measurement noise or smoothing: an unbiased fit."""
    return synthetic_harem(
        n_instances=6, seed=1, durations=[8.0] * 6, measurement_noise=0.0, smoothing_cutoff=0
    )


def _shared(library):
    return ForceModel(library=library, grouping="shared")


def _true_means(truth):
    return truth.shared.groupby("term")["value"].mean()


# -- ranking ---------------------------------------------------------------------------------
def test_the_true_library_ranks_first(small_harem):
    data, truth = small_harem
    lib = truth.library
    candidates = {
        "true": lib,
        "without synchronisation": lib.without("synchronisation"),
        "without herder repulsion": lib.without("herder_repulsion"),
        "inertia only": ForceLibrary([Inertia()]),
    }
    table = compare_libraries(candidates, data, model=_shared(lib))
    assert table["library"].iloc[0] == "true"
    assert table["rank"].tolist() == [1, 2, 3, 4]
    assert table["delta"].iloc[0] == 0.0 and (table["delta"].iloc[1:] > 0).all()
    # the other metrics and the information criteria agree on the winner
    assert table.loc[table["r2_mean"].idxmax(), "library"] == "true"
    assert table.loc[table["directional_error_mean"].idxmin(), "library"] == "true"
    assert table.loc[table["aic"].idxmin(), "library"] == "true"
    assert table.loc[table["bic"].idxmin(), "library"] == "true"
    assert table.set_index("library").loc["true", "n_params"] == 36  # 6 terms x 6 mares
    assert (table["n_obs"] == table["n_obs"].iloc[0]).all()
    assert (table["rmse_se"] > 0).all() and (table["n_folds"] == 4).all()


def test_rank_by_r2_without_rollouts(small_harem):
    data, truth = small_harem
    lib = truth.library
    table = compare_libraries(
        {"inertia only": ForceLibrary([Inertia()]), "true": lib},
        data, model=_shared(lib), rollout=False, rank_by="r2", criteria=False,
    )
    assert table["library"].tolist() == ["true", "inertia only"]
    assert "rmse_mean" not in table and "aic" not in table
    with pytest.raises(ValueError, match="rank_by must be one of"):
        compare_libraries({"true": lib}, data, model=_shared(lib), rollout=False, rank_by="rmse")


# -- cross-validation ------------------------------------------------------------------------
def _rolled_alone(fitted, traj, moving_ids):
    """``fitted`` rolled over ``traj`` with coefficients for ``moving_ids`` only."""
    table = fitted.coefficients_
    table = table[table["individual"].isin(moving_ids)].assign(instance=traj.instance)
    model = ForceModel.from_coefficients(table, library=fitted.library_)
    return model.simulate(traj)[0]


def test_cross_validation_equals_fitting_every_fold_by_hand(small_harem):
    data, truth = small_harem
    model = _shared(truth.library)
    folds = cross_validate_model(model, data)
    per_individual = cross_validate_model(model, data, per_individual=True)
    assert list(folds["instances"]) == list(data.instances)
    assert (folds["n_train"] == 3).all()
    assert any(truth.resting.values())  # some mare rests in some instance
    for k, traj in enumerate(data):
        train = TrajectorySet(t for t in data if t.instance != traj.instance)
        fitted = clone(model).fit(train)
        moving = [m for m in traj.follower_ids if m not in truth.resting[traj.instance]]
        # resting mares are replayed from the data, not rolled
        assert sorted(per_individual.loc[per_individual["fold"] == k, "individual"]) == sorted(moving)
        rollout = _rolled_alone(fitted, traj, moving)
        if not truth.resting[traj.instance]:
            np.testing.assert_array_equal(rollout.simulated, fitted.simulate(traj)[0].simulated)
        assert folds.loc[k, "rmse"] == pytest.approx(np.nanmean(rollout.rmse()), rel=1e-10)
        assert folds.loc[k, "directional_error"] == pytest.approx(
            np.nanmean(rollout.directional_error()), rel=1e-10
        )
        assert folds.loc[k, "r2"] == pytest.approx(fitted.score(traj), rel=1e-10)
    mean_rmse = per_individual.groupby("fold")["rmse"].mean().to_numpy()
    np.testing.assert_allclose(mean_rmse, folds["rmse"].to_numpy(), rtol=1e-12)


def test_heading_target_scores_one_minus_directional_error(small_harem):
    data, truth = small_harem
    model = ForceModel(library=truth.library, grouping="pooled", target="heading")
    folds = cross_validate_model(model, data, cv=GroupKFold(n_splits=2))
    assert "rmse" not in folds  # no rollouts for the heading target by default
    assert len(folds) == 2
    for _, row in folds.iterrows():
        held = [data[label] for label in row["instances"].split(",")]
        train = TrajectorySet(t for t in data if t.instance not in row["instances"].split(","))
        fitted = clone(model).fit(train)
        assert row["step_directional_error"] == pytest.approx(1.0 - fitted.score(held), rel=1e-9)


def test_groups_keep_instances_together(small_harem):
    data, truth = small_harem
    folds = cross_validate_model(
        _shared(truth.library), data, cv=LeaveOneGroupOut(), groups=["a", "a", "b", "b"],
        rollout=False,
    )
    assert folds["instances"].tolist() == ["0,1", "2,3"]


def test_parallel_workers_give_the_same_numbers(small_harem):
    data, truth = small_harem
    lib = truth.library
    candidates = {"true": lib, "without attraction": lib.without("attraction")}
    one = compare_libraries(candidates, data[:3], model=_shared(lib), n_jobs=1)
    with parallel_config(backend="threading"):
        two = compare_libraries(candidates, data[:3], model=_shared(lib), n_jobs=2)
    pd.testing.assert_frame_equal(one, two)


def test_worker_tasks_survive_pickling(small_harem):
    """Process workers (joblib's loky, dask) receive the tasks pickled."""
    data, truth = small_harem
    splits = ((np.array([0, 1]), np.array([2])), (np.array([1, 2]), np.array([0])))
    task = _EvaluateTask(_shared(truth.library), data[:3], splits, True)
    copy = pickle.loads(pickle.dumps(task))
    assert copy.data.equals(data[:3])
    pd.testing.assert_frame_equal(copy().folds, task().folds)


# -- ablation --------------------------------------------------------------------------------
def test_ablation_hurts_most_without_a_large_term(small_harem):
    data, truth = small_harem
    table = ablation(_shared(truth.library), data, n_boot=300, seed=0, rollout=False)
    assert set(table["term"]) == set(truth.library.names)
    means = _true_means(truth)
    r2 = table[table["metric"] == "r2"].set_index("term")
    # the largest held-out loss comes from one of the two terms with true coefficients near 1
    assert means[r2["degradation"].idxmax()] >= 0.8
    # and the smallest from the term whose true coefficients are nearly all zero
    assert r2["degradation"].idxmin() == "attraction"
    assert r2.loc["inertia", "degrades"] and r2.loc["herder_repulsion", "degrades"]
    assert (table["low"] <= table["degradation"]).all() and (table["degradation"] <= table["high"]).all()
    np.testing.assert_allclose(r2["degradation"], -r2["change"])
    error = table[table["metric"] == "step_directional_error"].set_index("term")
    np.testing.assert_allclose(error["degradation"], error["change"])


def test_ablation_intervals_are_seeded(small_harem):
    data, truth = small_harem
    model = _shared(truth.library)
    a = ablation(model, data[:3], terms=["synchronisation"], n_boot=100, seed=5, rollout=False)
    b = ablation(model, data[:3], terms=["synchronisation"], n_boot=100, seed=np.random.default_rng(5),
                 rollout=False)
    pd.testing.assert_frame_equal(a, b)


def test_ablation_refuses_the_heading_reference(small_harem):
    data, truth = small_harem
    heading = ForceModel(library=truth.library, grouping="pooled", target="heading")
    with pytest.raises(ValueError, match="reference term 'inertia' of the heading target cannot"):
        ablation(heading, data, terms=["inertia"])
    with pytest.raises(ValueError, match=r"terms \['wind'\] are not in the library"):
        ablation(_shared(truth.library), data, terms=["wind"])


# -- bootstrap of the coefficients -----------------------------------------------------------
def test_bootstrap_intervals_cover_the_true_shared_coefficients(clean_harem):
    data, truth = clean_harem
    model = _shared(truth.library)
    table = bootstrap_coefficients(model, data, n_boot=150, seed=0)
    fitted = clone(model).fit(data)
    merged = table.merge(truth.shared.rename(columns={"value": "true"}), on=["individual", "term"])
    assert len(merged) == 36
    wide = fitted.coefficients_.set_index(["individual", "term"])["value"]
    np.testing.assert_allclose(
        merged.set_index(["individual", "term"])["estimate"], wide.loc[merged.set_index(["individual", "term"]).index]
    )
    assert (merged["low"] <= merged["estimate"] + 1e-12).all()
    assert (merged["estimate"] <= merged["high"] + 1e-12).all()
    covered = (merged["low"] - 1e-9 <= merged["true"]) & (merged["true"] <= merged["high"] + 1e-9)
    nonzero = merged["true"] > 0
    assert covered[nonzero].mean() >= 0.8, merged[~covered]
    assert (merged["n_boot"] == 150).all()
    again = bootstrap_coefficients(model, data[:4], n_boot=20, seed=0)
    pd.testing.assert_frame_equal(again, bootstrap_coefficients(model, data[:4], n_boot=20, seed=0))
    other = bootstrap_coefficients(model, data[:4], n_boot=20, seed=1)
    np.testing.assert_array_equal(other["estimate"], again["estimate"])
    assert not np.allclose(other["mean"], again["mean"])


def test_weighted_refit_equals_a_fit_on_repeated_instances(clean_harem):
    data, truth = clean_harem
    model = _shared(truth.library)
    data = data[:3]
    fitted = clone(model).fit(data)
    design = fitted.design(data)
    keys, rows = design.group_rows("shared")
    codes = {label: k for k, label in enumerate(data.instances)}
    weighted = _WeightedFit(
        model=clone(model), design=design,
        instance_code=np.array([codes[i] for i in design.instance]), groups=tuple(keys),
    )
    coef, present = weighted(np.array([2, 0, 1]))
    repeated = TrajectorySet(
        [data[0], data[0].replace(instance="0 again"), data[2]]
    )
    direct = clone(model).fit(repeated)
    lookup = {k: g for g, k in enumerate(direct.groups_)}
    for g, key in enumerate(keys):
        if key in lookup:
            assert present[g]
            np.testing.assert_allclose(
                np.nan_to_num(coef[g]), direct.coef_[lookup[key]], rtol=1e-9, atol=1e-12
            )
        else:
            assert not present[g] and np.isnan(coef[g]).all()


def test_bootstrap_refuses_specific_coefficients(small_harem):
    data, truth = small_harem
    specific = ForceModel(library=truth.library, grouping="specific")
    with pytest.raises(ValueError, match="grouping='specific'"):
        bootstrap_coefficients(specific, data)
    with pytest.raises(ValueError, match="grouping='specific'"):
        cross_validate_model(specific, data)
    with pytest.raises(ValueError, match="n_boot must be a positive integer, got 0"):
        bootstrap_coefficients(_shared(truth.library), data, n_boot=0)
    with pytest.raises(ValueError, match=r"confidence must be a number in \(0, 1\), got 1.5"):
        bootstrap_coefficients(_shared(truth.library), data, confidence=1.5)


# -- information criteria --------------------------------------------------------------------
def test_in_sample_criteria_from_the_residuals_of_every_fit(small_harem):
    data, truth = small_harem
    model = _shared(truth.library)
    info = in_sample_criteria(model, data)
    design = model.design(data)
    keys, rows = design.group_rows("shared")
    rss = sum(NonNegativeLeastSquares().fit(design.X[r], design.y[r]).objective_ for r in rows)
    assert info["n_obs"] == design.n_rows
    assert info["n_params"] == 6 * len(keys)
    assert info["rss"] == pytest.approx(rss, rel=1e-9)
    expected = information_criteria(rss, design.n_rows, 6 * len(keys))
    assert info["aic"] == pytest.approx(expected["aic"], rel=1e-9)
    assert info["bic"] == pytest.approx(expected["bic"], rel=1e-9)


# -- grid search -----------------------------------------------------------------------------
def test_grid_search_cv_finds_the_true_repulsion_radius(small_harem):
    data, truth = small_harem
    model = ForceModel(library=truth.library, regressor=NonNegativeRidge(alpha=0.0), grouping="shared")
    grid = tie_parameters({"library__repulsion__radius": [3.0, 4.0, 5.0], "regressor__alpha": [0.0]}, TIED)
    search = GridSearchCV(model, grid, cv=LeaveOneGroupOut(), error_score="raise")
    search.fit(list(data), groups=instance_labels(data))
    assert search.best_params_["library__repulsion__radius"] == 4.0
    assert search.best_params_["library__attraction__inner"] == 4.0
    assert len(search.cv_results_["params"]) == 3
    best = search.best_estimator_
    assert best.library_["attraction"].inner == 4.0 and best.library_["repulsion"].radius == 4.0
    assert best.coef_.shape == (6, 6)
    # the base estimator is untouched (GridSearchCV clones it)
    assert model.library["repulsion"].radius == 4.0 and not hasattr(model, "coef_")


def test_grid_search_with_rollout_scoring_returns_valid_parameters(small_harem):
    data, truth = small_harem
    model = ForceModel(library=truth.library, regressor=NonNegativeRidge(alpha=0.0), grouping="shared")
    search = grid_search(
        model, {"regressor__alpha": [0.0, 100.0]}, data[:3],
        scoring={"score": model_scorer, "rmse": rollout_rmse_scorer}, refit="score",
    )
    assert search.best_params_["regressor__alpha"] in (0.0, 100.0)
    rmse = search.cv_results_["mean_test_rmse"]
    assert rmse.shape == (2,) and np.isfinite(rmse).all() and (rmse < 0).all()
    assert search.best_estimator_.regressor_.alpha == search.best_params_["regressor__alpha"]
    with pytest.raises(ValueError, match="param_grid sets 'regressor__alpha' but model.regressor is None"):
        grid_search(ForceModel(library=truth.library, grouping="shared"), {"regressor__alpha": [1.0]}, data)


def test_tie_parameters_builds_one_sub_grid_per_leader_value():
    grid = tie_parameters({"a": [1, 2], "b": [0.1, 0.2, 0.3]}, {"c": "a"})
    assert grid == [
        {"b": [0.1, 0.2, 0.3], "a": [1], "c": [1]},
        {"b": [0.1, 0.2, 0.3], "a": [2], "c": [2]},
    ]
    with pytest.raises(ValueError, match="follows 'x', which is not in the grid"):
        tie_parameters({"a": [1]}, {"c": "x"})
    with pytest.raises(ValueError, match="leave it out of the grid"):
        tie_parameters({"a": [1], "c": [2]}, {"c": "a"})


# -- input checks ----------------------------------------------------------------------------
def test_bad_inputs_are_named(small_harem):
    data, truth = small_harem
    model = _shared(truth.library)
    with pytest.raises(ValueError, match="data must hold at least 2 instances to hold some out, got 1"):
        cross_validate_model(model, data[:1])
    with pytest.raises(TypeError, match="model must be a forcefit.model.ForceModel, got str"):
        cross_validate_model("harem", data)
    with pytest.raises(ValueError, match=r"groups must have one label per instance \(4,\), got shape \(2,\)"):
        cross_validate_model(model, data, groups=["a", "b"])
    with pytest.raises(TypeError, match="cv must be None, a number of folds or a scikit-learn splitter"):
        cross_validate_model(model, data, cv="loo")
    with pytest.raises(TypeError, match="candidate 'x' must be a ForceLibrary or a ForceModel, got int"):
        compare_libraries({"x": 3}, data)
    with pytest.raises(ValueError, match="candidates must hold at least one library or model"):
        compare_libraries({}, data)
    with pytest.raises(ValueError, match="n_jobs must be None or a non-zero integer, got 0"):
        cross_validate_model(model, data, n_jobs=0)
