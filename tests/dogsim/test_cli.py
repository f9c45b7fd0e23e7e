"""The dogsim command line."""

import json

import pytest

from dogsim.cli import COMMANDS, main


def test_evaluate_prints_json(capsys):
    assert main(["evaluate", "--policy", "heuristic", "--sheep", "6", "--episodes", "4", "--seed", "1",
                 "--max-steps", "60", "--json"]) == 0
    record = json.loads(capsys.readouterr().out)
    for key in ("success_rate", "ci95", "median_steps", "n_sheep", "n_episodes", "seed", "max_steps", "steps", "seconds"):
        assert key in record
    assert (record["n_sheep"], record["n_episodes"], record["seed"], record["max_steps"]) == (6, 4, 1, 60)
    assert len(record["steps"]) == 4 and record["policy"] == "heuristic"


def test_evaluate_prints_text(capsys):
    assert main(["evaluate", "--sheep", "4", "--episodes", "2", "--max-steps", "20"]) == 0
    out = capsys.readouterr().out
    assert "success rate" in out and "Wilson" in out and "median steps" in out


def test_simulate_writes_a_picture(tmp_path, capsys):
    path = tmp_path / "episode.png"
    assert main(["simulate", "--sheep", "8", "--seed", "2", "--max-steps", "30", "--plot", str(path), "--json"]) == 0
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    record = json.loads(capsys.readouterr().out)
    assert record["steps"] == 30 and record["plot"] == str(path)


def test_unknown_policy_is_a_clear_error(capsys):
    assert main(["evaluate", "--policy", "foo", "--sheep", "5"]) == 2
    err = capsys.readouterr().err
    assert "unknown policy 'foo': expected 'heuristic', 'naive', 'cooperative', 'clusters' or a path to a saved policy (.joblib)" in err


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["evaluate", "--sheep", "-3"], "argument --sheep: expected a positive integer, got -3"),
        (["evaluate", "--sheep", "5", "--episodes", "0"], "argument --episodes: expected a positive integer, got 0"),
        (["evaluate", "--sheep", "5", "--seed", "x"], "argument --seed: expected a non-negative integer, got 'x'"),
        (["evaluate", "--sheep", "5", "--goal-radius", "nan"], "argument --goal-radius: expected a finite number"),
    ],
)
def test_bad_counts_are_refused_by_argparse(argv, message, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(argv)
    assert exit_info.value.code == 2
    assert message in capsys.readouterr().err


def test_a_goal_outside_the_field_is_refused(capsys):
    assert main(["evaluate", "--sheep", "5", "--goal", "400", "0"]) == 2
    assert "goal must lie in the field [0, 300.0]^2, got (400, 0)" in capsys.readouterr().err


def test_subcommands_are_registered():
    assert {"evaluate", "simulate"} <= set(COMMANDS)


def test_simulate_writes_an_animation_that_opens(tmp_path, capsys):
    from PIL import Image

    path = tmp_path / "episode.gif"
    assert main(["simulate", "--sheep", "5", "--max-steps", "8", "--gif", str(path), "--every", "4", "--json"]) == 0
    record = json.loads(capsys.readouterr().out)
    assert record["gif"] == str(path) and record["plot"] is None
    with Image.open(path) as image:
        assert image.format == "GIF" and image.n_frames == 3


def test_simulate_needs_somewhere_to_write(tmp_path, capsys):
    assert main(["simulate", "--sheep", "5"]) == 2
    assert "give --plot PNG, --gif GIF or both" in capsys.readouterr().err
    assert main(["simulate", "--sheep", "5", "--gif", str(tmp_path / "a.png")]) == 2
    assert "--gif must end in .gif, got" in capsys.readouterr().err
