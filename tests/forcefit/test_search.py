"""Tests of forcefit.search: the radius search recovers a known radius, agrees with ForceModel,
and the nested cross-validation judges it on blocks it never saw."""

from __future__ import annotations

import numpy as np
import pytest

from forcefit.library import ForceLibrary
from forcefit.model import ForceModel
from forcefit.search import BlockDesigns, RadiusSearch, held_out_errors, nested_cross_validation
from forcefit.selection import tie_parameters
from forcefit.synthetic import harem
from forcefit.terms import ForceTerm, Inertia, NeighbourRepulsion, unit_vectors

REPULSION = [2.0, 3.0, 4.0, 5.0, 6.0]


@pytest.fixture(scope="module")
def mares():
    """Four instances of four mares moved by the harem library with repulsion within 4 BL."""
    data, truth = harem(
        n_instances=4, n_mares=4, durations=[12.0] * 4, seed=3, resting_probability=0.0,
        process_noise=0.02, measurement_noise=0.0, smoothing_cutoff=0, zone_width=0.0,
    )
    return data, truth


@pytest.fixture(scope="module")
def designs(mares):
    data, _ = mares
    return BlockDesigns([[t] for t in data])


def _grid():
    return tie_parameters(
        {"repulsion__radius": REPULSION}, {"attraction__inner": "repulsion__radius"}
    )


def test_the_search_finds_the_repulsion_radius_of_the_data(mares, designs):
    _, truth = mares
    assert truth.radii["repulsion"] == 4.0
    search = RadiusSearch(designs, truth.library, _grid(), groupings=("shared", "pooled"))
    table = search.cross_validate()
    assert list(table.columns) == [
        "repulsion__radius", "attraction__inner", "candidate", "grouping", "directional_error"
    ]
    assert len(table) == 2 * len(REPULSION)
    params, grouping = search.best(table)
    assert params == {"repulsion__radius": 4.0, "attraction__inner": 4.0}
    assert grouping == "shared"  # every mare has her own coefficients


@pytest.mark.parametrize("target", ["velocity", "heading"])
@pytest.mark.parametrize("grouping", ["shared", "pooled"])
def test_every_candidate_is_forcemodel_s_fit_and_error(mares, designs, target, grouping):
    data, truth = mares
    search = RadiusSearch(designs, truth.library, _grid(), target=target, groupings=(grouping,))
    train, held = [1, 2, 3], 0
    fit = search.fit(train, grouping)
    errors = search.errors(fit, held)
    assert fit.coef.shape == (len(REPULSION), len(fit.groups), len(truth.library))
    assert np.isfinite(fit.coef).any()
    for c, params in enumerate(search.params):
        if np.isnan(fit.coef[c]).all():  # a zone never occupied: ForceModel refuses it too
            with pytest.raises(ValueError, match="singular design"):
                search.model(params, grouping, train)
            continue
        model = search.model(params, grouping, train, heading_loss="perpendicular")
        table = model.coefficients_.pivot_table(index="individual", columns="term", values="value")
        rows = [fit.groups.index(i) for i in table.index]
        np.testing.assert_allclose(table[list(model.terms_)], fit.coef[c, rows], atol=1e-9)
        baseline = ForceModel(ForceLibrary([Inertia()]), grouping=grouping).fit(data[1:])
        scored = held_out_errors(model, baseline, data[0])
        assert len(scored) == np.isfinite(errors[c]).sum()
        np.testing.assert_allclose(scored["model"].mean(), np.nanmean(errors[c]), rtol=1e-9)


class TowardsHerder(ForceTerm):
    """``strength`` times the unit vector towards the herder within 9 BL of it: the opposite of
    the mares' herder repulsion, so a term at 0 whatever its strength."""

    default_name = "towards_herder"
    requires_herder = True

    def __init__(self, strength: float = 1.0, *, name: str | None = None) -> None:
        self.strength = strength
        self._init_name(name)

    def compute(self, scene):
        offset = scene.herder[:, None, :] - scene.positions
        near = np.linalg.norm(offset, axis=-1) < 9.0
        return self.strength * unit_vectors(offset) * near[..., None]


def test_candidates_that_differ_only_in_a_term_at_zero_tie_exactly(mares, designs):
    # the columns differ, but the term gets 0: the other coefficients must not depend on it,
    # also when later columns are factored after it
    _, truth = mares
    inertia, *others = truth.library.terms
    library = ForceLibrary([inertia, TowardsHerder(), *others])
    search = RadiusSearch(designs, library, {"towards_herder__strength": [1.0, 2.0, 3.0]})
    fit = search.fit([0, 1, 2], "shared")
    assert (fit.coef[:, :, 1] == 0.0).all()
    errors = search.errors(fit, 3)
    for c in (1, 2):
        np.testing.assert_array_equal(fit.coef[c], fit.coef[0])
        np.testing.assert_array_equal(errors[c], errors[0])
    table = search.cross_validate()
    assert search.best(table)[0] == {"towards_herder__strength": 1.0}  # a tie: the first


def test_a_library_of_the_training_data_is_built_per_training_set(mares, designs):
    _, truth = mares
    seen = []

    def library(train):
        seen.append(train.instances)
        return truth.library

    search = RadiusSearch(designs, library, _grid())
    search.cross_validate([0, 1, 2])
    assert sorted(seen) == sorted([(i, j) for i, j in [("1", "2"), ("0", "2"), ("0", "1")]])


def test_nested_cross_validation_scores_every_block_with_radii_chosen_without_it(mares, designs):
    _, truth = mares
    search = RadiusSearch(designs, truth.library, _grid(), groupings=("shared",))
    result = nested_cross_validation(search)
    assert list(result.folds["block"]) == [0, 1, 2, 3]
    assert result.train == [[1, 2, 3], [0, 2, 3], [0, 1, 3], [0, 1, 2]]
    assert set(result.folds["repulsion__radius"]) == {4.0}
    assert (result.folds["model"] < result.folds["baseline"]).all()  # forces beat inertia
    assert result.folds["n_rows"].sum() == len(result.rows)
    assert list(result.rows.columns) == ["block", "instance", "frame", "agent", "model", "baseline"]


def test_bad_searches_are_refused_with_clear_messages(mares, designs):
    _, truth = mares
    with pytest.raises(TypeError, match="designs must be a BlockDesigns"):
        RadiusSearch(None, truth.library, _grid())
    with pytest.raises(ValueError, match="groupings must be a non-empty tuple"):
        RadiusSearch(designs, truth.library, _grid(), groupings=("specific",))
    with pytest.raises(ValueError, match="target must be 'velocity' or 'heading'"):
        RadiusSearch(designs, truth.library, _grid(), target="speed")
    with pytest.raises(TypeError, match=r"param_grid\['repulsion__radius'\] must be a list"):
        RadiusSearch(designs, truth.library, {"repulsion__radius": 4.0})
    invalid = RadiusSearch(designs, truth.library, {"attraction__outer": [1.0]})
    with pytest.raises(ValueError, match="no point of param_grid makes a valid library"):
        invalid.cross_validate()
    lonely = RadiusSearch(designs, ForceLibrary([NeighbourRepulsion(4.0)]), {})
    with pytest.raises(ValueError, match="must hold the reference term"):
        lonely.fit([0, 1], "shared")
    with pytest.raises(ValueError, match="blocks must hold at least 2 blocks"):
        BlockDesigns([designs.blocks[0]])
