"""Tests of forcefit.splitters: contiguous blocks of one recording, and the scikit-learn splitter
with GridSearchCV and cross_validate, on design rows and on lists of trajectories."""

from __future__ import annotations

import numpy as np
import pytest
from sklearn.model_selection import GridSearchCV, cross_validate

from forcefit.library import harem as harem_library
from forcefit.model import ForceModel
from forcefit.regressors import NonNegativeLeastSquares, NonNegativeRidge
from forcefit.selection import instance_labels
from forcefit.splitters import ContiguousBlocks, block_edges, contiguous_blocks
from forcefit.synthetic import harem


@pytest.fixture(scope="module")
def recording():
    data, _ = harem(n_instances=1, n_mares=4, durations=[20.0], seed=1, resting_probability=0.0)
    return data[0]


def test_block_edges_cut_nearly_equal_contiguous_blocks():
    np.testing.assert_array_equal(block_edges(508, 5), [0, 102, 203, 305, 406, 508])
    np.testing.assert_array_equal(block_edges(10, 3), [0, 3, 7, 10])
    with pytest.raises(ValueError, match="n_blocks must be an integer >= 2, got 1"):
        block_edges(10, 1)
    with pytest.raises(ValueError, match="n_frames must be an integer >= 5, got 3"):
        block_edges(3, 5)


def test_contiguous_blocks_are_the_recording_in_order(recording):
    blocks = contiguous_blocks(recording, 4)
    assert blocks.instances == ("block0", "block1", "block2", "block3")
    np.testing.assert_array_equal(
        np.concatenate([b.positions for b in blocks]), recording.positions
    )
    assert {b.ids for b in blocks} == {recording.ids} and blocks[0].herder == recording.herder
    with pytest.raises(TypeError, match="traj must be a forcefit.data.Trajectories"):
        contiguous_blocks(blocks, 2)


def test_the_splitter_holds_out_contiguous_spans_of_time_in_order():
    times = np.array([0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11])
    folds = list(ContiguousBlocks(3).split(times, groups=times))
    assert [test.tolist() for _, test in folds] == [[0, 1, 2, 3], [4, 5, 6, 7], [8, 9, 10, 11]]
    for train, test in folds:
        assert sorted([*train, *test]) == list(range(12))
    seconds = np.linspace(0.0, 2.0, 9)  # seconds: the last time closes the last block
    assert [t.tolist() for _, t in ContiguousBlocks(2).split(seconds, groups=seconds)] == [
        [0, 1, 2, 3], [4, 5, 6, 7, 8]
    ]
    labels = np.array(["b1", "b1", "b0", "b2", "b2"])  # labels: in order of first appearance
    assert [t.tolist() for _, t in ContiguousBlocks(None).split(labels, groups=labels)] == [
        [0, 1], [2], [3, 4]
    ]
    assert ContiguousBlocks(None).get_n_splits(groups=labels) == 3
    assert ContiguousBlocks(4).get_n_splits() == 4


def test_the_splitter_refuses_what_it_cannot_cut():
    with pytest.raises(ValueError, match="ContiguousBlocks needs groups"):
        list(ContiguousBlocks(2).split(np.zeros(4)))
    with pytest.raises(ValueError, match=r"block 1 \(times 1 to 2\) holds no sample"):
        list(ContiguousBlocks(3).split(np.zeros(3), groups=[0, 0.5, 3]))
    with pytest.raises(ValueError, match="groups must be numbers"):
        list(ContiguousBlocks(2).split(np.zeros(2), groups=["a", "b"]))
    with pytest.raises(ValueError, match="groups must have one entry per sample"):
        ContiguousBlocks(None).get_n_splits(np.zeros(3), groups=[0, 1])


def test_cross_validate_on_design_rows_with_frames_as_groups(recording):
    design = harem_library().design(recording)
    scores = cross_validate(
        NonNegativeLeastSquares(), design.X, design.y, groups=design.frame,
        cv=ContiguousBlocks(4), return_indices=True,
    )
    assert len(scores["test_score"]) == 4 and np.isfinite(scores["test_score"]).all()
    spans = [(design.frame[t].min(), design.frame[t].max()) for t in scores["indices"]["test"]]
    assert all(a[1] < b[0] for a, b in zip(spans, spans[1:], strict=False))  # in time order


def test_grid_search_over_a_force_model_on_blocks_of_one_recording(recording):
    blocks = contiguous_blocks(recording, 3)
    search = GridSearchCV(
        ForceModel(harem_library(), NonNegativeRidge(), grouping="shared"),
        {"regressor__alpha": [0.0, 1e6]},
        cv=ContiguousBlocks(n_blocks=None),
    )
    search.fit(list(blocks), groups=instance_labels(blocks))
    assert search.n_splits_ == 3
    assert search.best_params_ == {"regressor__alpha": 0.0}  # a huge ridge shrinks every force
    scores = cross_validate(
        ForceModel(harem_library(), grouping="pooled"), list(blocks),
        groups=np.arange(3), cv=ContiguousBlocks(3),
    )
    assert len(scores["test_score"]) == 3
