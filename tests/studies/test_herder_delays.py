"""The delays section of the herder study, at tiny sizes."""

from studies.herder.delays import TRUE_DELAYS, run

TINY = {
    "seeds": [0],
    "n_instances": 2,
    "duration": 4.0,
    "max_delay": 10,
    "n_bootstrap": 2,
    "dog_episodes": 2,
    "dog_sheep": 8,
    "dog_steps": 60,
    "dog_bootstrap": 0,
}


def test_delays_section_runs_and_reports(tmp_path):
    result = run(tmp_path, quick=True, n_jobs=1, progress=None, sizes=TINY)
    summary = result["summary"]
    assert summary["true"] == TRUE_DELAYS and summary["n_seeds"] == 1
    seed = summary["seeds"]["0"]
    assert set(seed["estimated"]) == set(TRUE_DELAYS)
    assert all(lo <= seed["estimated"][t] <= hi for t, (lo, hi) in seed["intervals"].items())
    assert seed["coefficient_error"]["max_relative"] >= 0
    assert set(summary["recovered_exactly"]) == set(TRUE_DELAYS)
    dog = summary["dogsim"]
    assert dog["true_shift"] == -1
    assert set(dog["state"]) == {"centre_attraction", "repulsion", "dog_repulsion"}
    assert dog["dog_shift"] == dog["state"]["dog_repulsion"] - dog["response"]["dog_repulsion"]
    assert "A synthetic harem" in result["markdown"]
    assert "(delay_profiles.png)" in result["markdown"]
    assert (tmp_path / "delay_profiles.png").is_file()
    # finished cells are cached: a second run reads them
    again = run(tmp_path, quick=True, n_jobs=1, progress=None, sizes=TINY)
    assert again["summary"] == summary
