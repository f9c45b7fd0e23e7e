"""The kernels study end to end on tiny settings (the kernels themselves: tests/forcefit/test_kernels.py)."""

from __future__ import annotations

import json

import pytest

from studies.kernels import KernelsConfig, headline_rows, run


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    out = tmp_path_factory.mktemp("kernels")
    config = KernelsConfig(
        out=out, harem_instances=4, harem_mares=4, harem_spacing=1.0, harem_counts=(2, 3),
        sheep_episodes=4, sheep_n=10, sheep_steps=120, sheep_counts=(2, 3), sheep_dog_spacing=10.0,
        sheep_smoothness=(1e-3,), n_bootstrap=2, sheep_bootstrap=0, verbose=False,
    )
    return run(config)


def test_the_summary_holds_every_kernel_true_and_recovered_and_the_errors(tiny):
    summary = json.loads((tiny.out / "summary.json").read_text())
    kinds = {"harem": {"neighbours", "herder"}, "sheep": {"neighbours", "herder", "centre"}}
    for name in ("harem", "sheep"):
        part = summary[name]
        assert set(part["kernels"]) == kinds[name]
        assert part["penalty"] in ("second_difference", "total_variation")
        assert set(part["cv_scores"]["penalty"]) == {"second_difference", "total_variation"}
        for zone in part["kernels"].values():
            for side in ("true", "recovered"):
                assert {"sign_change", "vanishes_beyond"} <= set(zone[side])
        for key in ("heldout_rmse_kernel", "heldout_rmse_typed", "convergence_slope"):
            assert isinstance(part[key], float)
        assert [c["instances"] for c in part["convergence"]] == [2, 3]
    assert summary["harem"]["kernels"]["neighbours"]["true"] == {
        "sign_change": 4.0, "vanishes_beyond": 7.0, "first_zone_ends": 4.0
    }
    assert summary["sheep"]["kernels"]["herder"]["true"]["vanishes_beyond"] == 65.0
    assert len(headline_rows(summary)) == 4


def test_the_figures_and_tables_are_written(tiny):
    for name in ("kernels_harem.png", "kernels_sheep.png", "convergence.png", "kernels.csv",
                 "zones.csv", "convergence.csv", "report.md"):
        assert (tiny.out / name).is_file()
    assert "kernels_harem.png" in (tiny.out / "report.md").read_text()


def test_bad_settings_are_refused():
    with pytest.raises(ValueError, match="harem_counts must not exceed the 3 training instances"):
        KernelsConfig(harem_instances=4, harem_counts=(2, 5)).effective()
