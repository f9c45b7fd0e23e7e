"""The generated command lines of the converted studies accept what their own parsers accepted.

For every study converted to the contract of :mod:`studies._common`, ``BEFORE`` holds the options
of its ``--help`` before the conversion, as they stand in the usage line (name, metavar, nargs,
choices), and ``ADDED`` the options the generated parser adds (the Config's other fields). The
defaults before the conversion, and what each old option sets, are pinned too.
"""

from __future__ import annotations

import argparse
import importlib

import pytest

from studies._common import from_arguments

BEFORE = {
    "heuristic": [
        "--out DIR", "--quick", "--sizes N [N ...]", "--episodes EPISODES", "--seed SEED",
        "--limits STEPS [STEPS ...]", "--n-jobs N_JOBS", "--quiet",
    ],
    "nonlinear": [
        "--out DIR", "--quick", "--starts STARTS", "--seed SEED", "--scans SWEEPS [SWEEPS ...]",
        "--horizon FRAMES", "--stride FRAMES", "--test INSTANCE [INSTANCE ...]", "--literal", "--quiet",
    ],
    "time_varying": [
        "--out DIR", "--quick", "--seeds SEED [SEED ...]", "--n-jobs N_JOBS", "--quiet", "--benchmark", "--json",
        "--frames T", "--terms K", "--runs RUNS", "--seed SEED",
        "--methods {clarabel,cvxpy} [{clarabel,cvxpy} ...]", "--penalties {tv,l2} [{tv,l2} ...]",
    ],
    "model_selection": [
        "--out DIR", "--quick", "--seed SEED", "--n-jobs N_JOBS", "--no-harem", "--no-sheep", "--fresh", "--quiet",
    ],
    "sheep_recovery": [
        "--out DIR", "--quick", "--sizes N [N ...]", "--noise [E ...]", "--noise-sheep N", "--replicates REPLICATES",
        "--episodes EPISODES", "--max-steps MAX_STEPS", "--seed SEED", "--n-jobs N_JOBS", "--quiet",
    ],
    "harem": [
        "--data FILE.csv", "--out DIR", "--width BL", "--lowpass HZ", "--fps FPS", "--seed SEED", "--quick",
        "--instance-variation SD", "--linkage {single,complete,average,weighted,ward}", "--no-one-mode", "--quiet",
    ],
    "ablation": [
        "--out DIR", "--quick", "--seed SEED", "--n-jobs N_JOBS", "--n-boot N_BOOT", "--no-harem", "--no-sheep",
        "--fresh", "--quiet",
    ],
    "bc_learning_curve": [
        "--out DIR", "--quick", "--demos T [T ...]", "--seeds SEEDS [SEEDS ...]", "--sheep SHEEP",
        "--encodings ENCODINGS [ENCODINGS ...]", "--epochs EPOCHS", "--eval-episodes EVAL_EPISODES",
        "--eval-seed EVAL_SEED", "--dagger-rounds DAGGER_ROUNDS", "--n-jobs N_JOBS", "--quiet",
    ],
    "bc_generalisation": [
        "--out DIR", "--quick", "--train-sizes N [N ...]", "--test-sizes N [N ...]",
        "--kinds {bc-thesis,bc-relative,dagger-thesis,dagger-relative} "
        "[{bc-thesis,bc-relative,dagger-thesis,dagger-relative} ...]",
        "--limit-sizes [N ...]", "--seed SEED", "--eval-seed EVAL_SEED", "--n-jobs N_JOBS", "--quiet",
    ],
    "fish": [
        "--data FILE.npy", "--out DIR", "--body-length PX", "--fps FPS", "--cutoff HZ", "--max-gap S",
        "--long-gaps {split,keep}", "--min-speed BL/S", "--blocks BLOCKS", "--arena {auto,circle,rectangle}",
        "--wall-width BL", "--target {heading,velocity}", "--wall-inward", "--arena-from {recording,training}",
        "--groupings G1,G2", "--heading-loss {cosine,perpendicular}", "--no-centre", "--no-compare",
        "--repulsion R1,R2,...", "--attraction R1,R2,...", "--synchronisation R1,R2,...", "--wall R1,R2,...", "--quiet",
    ],
}

ADDED = {
    "heuristic": [],
    "nonlinear": ["--n-jobs N_JOBS", "--data FILE.csv", "--fps FPS"],
    "time_varying": [
        "--duration S", "--change-at S", "--individual {mare1,mare2,mare3,mare4,mare5,mare6}",
        "--factors F [F ...]", "--fps FPS",
    ],
    "model_selection": [
        "--data FILE.csv", "--fps FPS", "--alphas ALPHA [ALPHA ...]", "--radii BL [BL ...]",
        "--sheep-radii M [M ...]", "--sheep-dog-radii M [M ...]", "--candidates NAME [NAME ...]",
    ],
    "sheep_recovery": [],
    "harem": ["--n-jobs N_JOBS"],
    "ablation": [
        "--data FILE.csv", "--fps FPS", "--n-boot-coefficients N_BOOT_COEFFICIENTS", "--confidence CONFIDENCE",
    ],
    "bc_learning_curve": [
        "--reference-demos T", "--hidden-layer-sizes UNITS [UNITS ...]", "--max-steps STEPS", "--dagger-demos T",
        "--dagger-episodes DAGGER_EPISODES", "--dagger-epochs DAGGER_EPOCHS", "--stopped-seeds [SEED ...]",
        "--phase-demos T [T ...]",
    ],
    "bc_generalisation": [
        "--n-demos N_DEMOS", "--eval-episodes EVAL_EPISODES", "--max-steps STEPS", "--epochs EPOCHS",
        "--hidden-layer-sizes UNITS [UNITS ...]", "--dagger-rounds DAGGER_ROUNDS", "--dagger-episodes DAGGER_EPISODES",
        "--dagger-epochs DAGGER_EPOCHS", "--limit-test-sizes [N ...]", "--limit-encoding {thesis,relative}",
        "--setup {chapter2,chapter3}",
    ],
    "fish": ["--quick", "--min-displacement BL", "--min-activity MIN_ACTIVITY", "--n-jobs N_JOBS", "--no-second",
             "--horizons S1,S2,...", "--turn-horizon S", "--kernel-bootstrap N",
             "--kernel-smoothness S1,S2,..."],
}

#: the Config of an empty command line, before the conversion (the old parsers' defaults)
DEFAULTS = {
    "heuristic": dict(out="results/heuristic", quick=False, flock_sizes=(5, 25, 50, 100, 150), n_episodes=125,
                      seed=0, time_limits=(500, 1500), n_jobs=1, verbose=True),
    "nonlinear": dict(out="results/nonlinear", quick=False, starts=8, seed=0, scans=(0, 1), horizon=30,
                      stride=60, test=("0", "3", "6", "9"), literal=False, verbose=True),
    "time_varying": dict(out="results/time_varying", quick=False, seeds=tuple(range(10)), n_jobs=1, verbose=True),
    "model_selection": dict(out="results/model_selection", quick=False, seed=0, n_jobs=1, harem=True, sheep=True,
                            cache=True, verbose=True),
    "sheep_recovery": dict(out="results/sheep_recovery", quick=False, flock_sizes=(5, 25, 50, 100),
                           noise_levels=(0.1, 0.3, 0.6, 1.0), noise_sheep=25, n_replicates=5, n_episodes=4,
                           max_steps=250, seed=0, n_jobs=1, verbose=True),
    "harem": dict(data=None, out="results/harem", width=1.0, lowpass=None, fps=None, seed=0, quick=False,
                  instance_variation=0.0, linkage="average", one_mode=True, verbose=True),
    "ablation": dict(out="results/ablation", quick=False, seed=0, n_jobs=1, n_boot=None, harem=True, sheep=True,
                     cache=True, verbose=True),
    "bc_learning_curve": dict(out="results/bc_learning_curve", quick=False, demos=(5, 10, 20, 40, 80, 100, 125, 150),
                              seeds=(0, 1, 2), n_sheep=25, encodings=("thesis", "relative"), epochs=None,
                              eval_episodes=125, eval_seed=1000, dagger_rounds=4, n_jobs=2, verbose=True),
    "bc_generalisation": dict(out="results/bc_generalisation", quick=False, train_sizes=(25, 30, 40),
                              test_sizes=(5, 10, 25, 50, 70, 100, 150),
                              kinds=("bc-thesis", "bc-relative", "dagger-thesis", "dagger-relative"),
                              limit_sizes=(3, 10, 25, 50, 85), seed=0, eval_seed=1000, n_jobs=2, verbose=True),
    "fish": dict(data=None, out="results/fish", body_length=None, fps=None, cutoff=None, max_gap=0.4,
                 on_long_gap="split", min_speed=0.5, n_blocks=5, arena="auto", wall_width=0.0, target="heading",
                 wall_approach=True, arena_from="recording", groupings=("shared", "pooled"), heading_loss="cosine",
                 centre_attraction=True, compare=True, repulsion=(0.5, 1.0, 1.5, 2.0), attraction=(3.0, 5.0, 8.0, 12.0),
                 synchronisation=(1.0, 2.0, 4.0, 8.0), wall=(0.25, 0.5, 1.0, 2.0), verbose=True),
}

#: every old option given, and the settings it made before the conversion
GIVEN = {
    "heuristic": (
        "--out d --quick --sizes 3 4 --episodes 7 --seed 2 --limits 9 --n-jobs 2 --quiet",
        dict(out="d", quick=True, flock_sizes=(3, 4), n_episodes=7, seed=2, time_limits=(9,), n_jobs=2,
             verbose=False),
    ),
    "nonlinear": (
        "--out d --quick --starts 3 --seed 1 --scans 0 2 --horizon 10 --stride 5 --test 1 2 --literal --quiet",
        dict(out="d", quick=True, starts=3, seed=1, scans=(0, 2), horizon=10, stride=5, test=("1", "2"),
             literal=True, verbose=False),
    ),
    "time_varying": (
        "--out d --quick --seeds 4 5 --n-jobs 2 --quiet",
        dict(out="d", quick=True, seeds=(4, 5), n_jobs=2, verbose=False),
    ),
    "model_selection": (
        "--out d --quick --seed 3 --n-jobs 2 --no-harem --no-sheep --fresh --quiet",
        dict(out="d", quick=True, seed=3, n_jobs=2, harem=False, sheep=False, cache=False, verbose=False),
    ),
    "sheep_recovery": (
        "--out d --quick --sizes 3 4 --noise 0.2 --noise-sheep 7 --replicates 2 --episodes 3 --max-steps 9 --seed 1 "
        "--n-jobs 2 --quiet",
        dict(out="d", quick=True, flock_sizes=(3, 4), noise_levels=(0.2,), noise_sheep=7, n_replicates=2, n_episodes=3,
             max_steps=9, seed=1, n_jobs=2, verbose=False),
    ),
    "harem": (
        "--data h.csv --out d --width 0 --lowpass 5 --fps 25 --seed 2 --quick --instance-variation 0.3 "
        "--linkage ward --no-one-mode --quiet",
        dict(data="h.csv", out="d", width=0.0, lowpass=5.0, fps=25.0, seed=2, quick=True, instance_variation=0.3,
             linkage="ward", one_mode=False, verbose=False),
    ),
    "ablation": (
        "--out d --quick --seed 3 --n-jobs 2 --n-boot 50 --no-harem --no-sheep --fresh --quiet",
        dict(out="d", quick=True, seed=3, n_jobs=2, n_boot=50, harem=False, sheep=False, cache=False, verbose=False),
    ),
    "bc_learning_curve": (
        "--out d --quick --demos 3 6 --seeds 4 --sheep 9 --encodings relative --epochs 7 --eval-episodes 11 "
        "--eval-seed 12 --dagger-rounds 0 --n-jobs 1 --quiet",
        dict(out="d", quick=True, demos=(3, 6), seeds=(4,), n_sheep=9, encodings=("relative",), epochs=7,
             eval_episodes=11, eval_seed=12, dagger_rounds=0, n_jobs=1, verbose=False),
    ),
    "bc_generalisation": (
        "--out d --quick --train-sizes 7 --test-sizes 8 9 --kinds bc-relative dagger-thesis --limit-sizes "
        "--seed 3 --eval-seed 4 --n-jobs 1 --quiet",
        dict(out="d", quick=True, train_sizes=(7,), test_sizes=(8, 9), kinds=("bc-relative", "dagger-thesis"),
             limit_sizes=(), seed=3, eval_seed=4, n_jobs=1, verbose=False),
    ),
    "fish": (
        "--data f.npy --out d --body-length 20 --fps 25 --cutoff 4 --max-gap 0.2 --long-gaps keep --min-speed 0.3 "
        "--blocks 4 --arena circle --wall-width 0.5 --target velocity --wall-inward --arena-from training "
        "--groupings pooled --heading-loss perpendicular --no-centre --no-compare --repulsion 1,2 --attraction 6 "
        "--synchronisation 3,5 --wall 0.5 --quiet",
        dict(data="f.npy", out="d", body_length=20.0, fps=25.0, cutoff=4.0, max_gap=0.2, on_long_gap="keep",
             min_speed=0.3, n_blocks=4, arena="circle", wall_width=0.5, target="velocity", wall_approach=False,
             arena_from="training", groupings=("pooled",), heading_loss="perpendicular", centre_attraction=False,
             compare=False, repulsion=(1.0, 2.0), attraction=(6.0,), synchronisation=(3.0, 5.0), wall=(0.5,),
             verbose=False),
    ),
}

#: a bad value on each study's command line and the message it is refused with
REFUSED = {
    "heuristic": ("--episodes 0", "n_episodes must be a positive integer, got 0"),
    "nonlinear": ("--starts 0", "starts must be a positive integer, got 0"),
    "time_varying": ("--seeds -1", "seeds must be a non-empty sequence of non-negative integers, got (-1,)"),
    "model_selection": ("--n-jobs 0", "n_jobs must be a non-zero integer, got 0"),
    "sheep_recovery": ("--replicates 1", "n_replicates must be an integer >= 2, got 1"),
    "performance": ("report --sim-runs 0", "sim_runs must be a positive integer, got 0"),
    "harem": ("--lowpass 0", "lowpass must be None or a positive finite number, got 0.0"),
    "ablation": ("--n-boot 0", "n_boot must be None or a positive integer, got 0"),
    "bc_learning_curve": ("--seeds 0 --eval-seed 0",
                          "eval_seed must differ from the training seeds [0], got 0"),
    "bc_generalisation": ("--test-sizes 0", "test_sizes must be a non-empty sequence of positive integers, got (0,)"),
    "fish": ("--blocks 2", "n_blocks must be an integer >= 3, got 2"),
}


def usage(parser: argparse.ArgumentParser) -> list[str]:
    """Every option of ``parser`` as its usage line shows it (``--sizes N [N ...]``), but ``-h``."""
    formatter = parser._get_formatter()
    shown = []
    for action in parser._actions:
        if isinstance(action, argparse._HelpAction):
            continue
        option = action.option_strings[-1]
        if action.nargs == 0:
            shown.append(option)
        else:
            metavar = formatter._get_default_metavar_for_optional(action)
            shown.append(f"{option} {formatter._format_args(action, metavar)}")
    return shown


def study(name: str):
    return importlib.import_module(f"studies.{name}").STUDY


@pytest.mark.parametrize("name", sorted(BEFORE))
def test_the_generated_parser_lists_the_options_of_before_and_the_added_ones(name):
    options = usage(study(name).parser())
    assert [o for o in BEFORE[name] if o not in options] == []
    assert sorted(set(options) - set(BEFORE[name])) == sorted(ADDED[name])
    assert len(options) == len(set(options))


@pytest.mark.parametrize("name", sorted(BEFORE))
def test_the_defaults_and_the_meaning_of_every_old_option_stay(name):
    definition = study(name)
    parser = definition.parser()
    empty = from_arguments(definition.config, parser.parse_args([]))
    assert {k: getattr(empty, k) for k in DEFAULTS[name]} == DEFAULTS[name]
    assert empty == definition.config()
    argv, expected = GIVEN[name]
    given = from_arguments(definition.config, parser.parse_args(argv.split()))
    assert {k: getattr(given, k) for k in expected} == expected


@pytest.mark.parametrize("name", sorted(REFUSED))
def test_bad_values_are_refused_with_exit_status_2(name, tmp_path, capsys):
    argv, message = REFUSED[name]
    assert study(name).main([*argv.split(), "--out", str(tmp_path / name), "--quiet"]) == 2
    assert f"studies.{name}: error: {message}" in capsys.readouterr().err
    assert not (tmp_path / name).exists()  # refused before anything is written


def test_the_benchmark_options_of_time_varying():
    from studies.time_varying import BenchmarkSettings

    parser = study("time_varying").parser()
    arguments = parser.parse_args("--benchmark --json --frames 500 --terms 3 --runs 1 --seed 4 --methods cvxpy "
                                  "--penalties l2".split())
    assert arguments.benchmark
    assert from_arguments(BenchmarkSettings, arguments) == BenchmarkSettings(
        as_json=True, frames=500, terms=3, runs=1, seed=4, methods=("cvxpy",), penalties=("l2",))
    assert from_arguments(BenchmarkSettings, parser.parse_args([])) == BenchmarkSettings(
        as_json=False, frames=10_000, terms=6, runs=3, seed=0, methods=("clarabel", "cvxpy"), penalties=("tv", "l2"))
    with pytest.raises(SystemExit):
        parser.parse_args(["--methods", "scipy"])


#: the studies whose command line is subcommands (:class:`studies._common.Commands`): per
#: subcommand, its options before the conversion, the ones added, its defaults then, and every
#: old option given with the settings it made
COMMANDS = {
    "performance": {
        "sim": (["--sizes N [N ...]", "--episodes EPISODES", "--steps STEPS", "--runs RUNS", "--json",
                 "--blas-threads BLAS_THREADS"], [],
                dict(sizes=(25, 100, 400, 1000, 2000), episodes=125, steps=100, runs=3, as_json=False, blas_threads=1),
                ("--sizes 4 8 --episodes 2 --steps 3 --runs 1 --json --blas-threads 0",
                 dict(sizes=(4, 8), episodes=2, steps=3, runs=1, as_json=True, blas_threads=0))),
        "fit": (["--runs RUNS", "--tv-frames TV_FRAMES", "--no-time-varying", "--json", "--blas-threads BLAS_THREADS"],
                [], dict(runs=7, tv_frames=10_000, time_varying=True, as_json=False, blas_threads=1),
                ("--runs 2 --tv-frames 40 --no-time-varying --json --blas-threads 2",
                 dict(runs=2, tv_frames=40, time_varying=False, as_json=True, blas_threads=2))),
        "bc": (["--encodings ENCODINGS [ENCODINGS ...]", "--sheep SHEEP", "--demos DEMOS", "--episodes EPISODES",
                "--epochs EPOCHS", "--json", "--blas-threads BLAS_THREADS"],
               ["--no-previous", "--success-sizes [SUCCESS_SIZES ...]", "--curve-every K"],
               dict(encodings=("thesis", "relative"), sheep=25, demos=125, episodes=125, epochs=None, as_json=False,
                    blas_threads=1),
               ("--encodings relative --sheep 5 --demos 2 --episodes 3 --epochs 4 --json --blas-threads 0",
                dict(encodings=("relative",), sheep=5, demos=2, episodes=3, epochs=4, as_json=True, blas_threads=0))),
        "all": (["--json", "--blas-threads BLAS_THREADS"], [], dict(as_json=False, blas_threads=1),
                ("--json --blas-threads 3", dict(as_json=True, blas_threads=3))),
        "report": (["--out DIR", "--quick", "--quiet"],
                   ["--benchmarks {sim,fit,tv,bc} [{sim,fit,tv,bc} ...]", "--sim-sizes N [N ...]",
                    "--sim-episodes SIM_EPISODES", "--sim-steps SIM_STEPS", "--sim-runs SIM_RUNS", "--fit-runs FIT_RUNS",
                    "--tv-frames TV_FRAMES", "--tv-runs TV_RUNS", "--bc-encodings [BC_ENCODINGS ...]",
                    "--bc-sheep BC_SHEEP", "--bc-demos BC_DEMOS", "--bc-eval-episodes BC_EVAL_EPISODES",
                    "--bc-epochs BC_EPOCHS", "--bc-max-steps BC_MAX_STEPS", "--n-jobs N_JOBS"],
                   dict(out="results/performance", quick=False, verbose=True),
                   ("--out d --quick --quiet", dict(out="d", quick=True, verbose=False))),
    },
}


def subcommands(name: str) -> dict[str, argparse.ArgumentParser]:
    """The subcommands of a study's command line, by name, in the order of its ``--help``."""
    [action] = [a for a in study(name).parser()._actions if isinstance(a, argparse._SubParsersAction)]
    return dict(action.choices)


def settings_of(name: str, command: str) -> type:
    definition = study(name)
    return definition.config if command == definition.commands.study else next(
        mode.settings for mode in definition.modes if mode.name == command)


@pytest.mark.parametrize(("name", "command"), [(n, c) for n, commands in COMMANDS.items() for c in commands])
def test_every_subcommand_takes_its_options_of_before_and_the_added_ones(name, command):
    assert list(subcommands(name)) == list(COMMANDS[name])
    before, added, defaults, (argv, expected) = COMMANDS[name][command]
    parser = subcommands(name)[command]
    options = usage(parser)
    assert [o for o in before if o not in options] == []
    assert sorted(set(options) - set(before)) == sorted(added) and len(options) == len(set(options))
    cls = settings_of(name, command)
    empty = from_arguments(cls, parser.parse_args([]))
    assert {k: getattr(empty, k) for k in defaults} == defaults and empty == cls()
    given = from_arguments(cls, parser.parse_args(argv.split()))
    assert {k: getattr(given, k) for k in expected} == expected

