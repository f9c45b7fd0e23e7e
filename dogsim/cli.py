"""The ``dogsim`` command line: evaluate a dog, draw an episode, train a dog by imitation.

::

    dogsim evaluate --policy heuristic --sheep 25 --episodes 125 --seed 0 [--max-steps 500] [--json]
    dogsim simulate --sheep 25 --seed 0 [--episode 0] [--max-steps 500] --plot episode.png
    dogsim simulate --sheep 25 --seed 0 --gif episode.gif [--every 2] [--fps 20]
    dogsim train --sheep 25 --demos 125 --seed 0 [--dagger ROUNDS] [--encoding thesis|relative]
                 [--epochs E] -o policy.joblib
    dogsim evaluate --policy policy.joblib --sheep 50 --episodes 125 --seed 1 --json

Each subcommand is a ``(configure, handler)`` pair in :data:`COMMANDS`: ``configure(parser)``
adds its arguments, ``handler(args) -> int`` runs it. A new subcommand (``dogsim train``)
registers itself there. Policies are resolved by :func:`dogsim.policies.load_policy`
(``"heuristic"``, or the path of a policy saved with joblib).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from collections.abc import Callable, Sequence
from typing import Any

from dogsim.env import SETUPS, HerdingConfig
from dogsim.policies import load_policy
from dogsim.render import animate_episode, plot_episode, pyplot
from dogsim.runner import run
from forcefit.validation import (
    argument_type,
    finite_number,
    non_negative_int,
    positive_int,
    probability,
)

#: the types of the options: text parsed, then checked (argparse names the option that failed)
_positive_int = argument_type(positive_int, int)
_non_negative_int = argument_type(non_negative_int, int)
_number = argument_type(finite_number)


def _add_task_arguments(parser: argparse.ArgumentParser, sheep_required: bool = True) -> None:
    """The herding task's options, shared by the subcommands."""
    parser.add_argument("--sheep", type=_positive_int, required=sheep_required, help="number of sheep N")
    parser.add_argument("--seed", type=_non_negative_int, default=0, help="root seed (default 0)")
    parser.add_argument(
        "--setup", choices=SETUPS, default="chapter2",
        help="the task: chapter2 (the thesis's chapter 2 field, the default) or chapter3 (the setup of "
        "its chapter 3 experiments, shepherd_gym's: HerdingConfig.thesis_chapter3())",
    )
    parser.add_argument(
        "--max-steps", type=_positive_int, default=None,
        help="time limit of an episode in simulator steps (default: the setup's, 500 in chapter2, "
        "1500 = 500 actions of 3 steps in chapter3)",
    )
    parser.add_argument(
        "--goal", type=_number, nargs=2, metavar=("X", "Y"), default=None,
        help="goal position in the field (default: the setup's, 0 0)",
    )
    parser.add_argument("--goal-radius", type=_number, default=None,
                        help="success radius (default: the setup's, 10 in chapter2, 1 in chapter3)")
    parser.add_argument(
        "--n-neighbours", type=_positive_int, default=None,
        help="attract each sheep to the centre of its n nearest neighbours (default: global centre)",
    )


def config_from_args(args: argparse.Namespace) -> HerdingConfig:
    """The :class:`HerdingConfig` that the task options describe (``--setup`` and its changes)."""
    config = HerdingConfig.named(getattr(args, "setup", "chapter2"))
    changes: dict[str, Any] = {}
    if args.n_neighbours is not None:
        changes["flock"] = {"n_neighbours": args.n_neighbours}
    if args.goal is not None:
        changes["goal"] = tuple(args.goal)
    for name in ("goal_radius", "max_steps"):
        if getattr(args, name) is not None:
            changes[name] = getattr(args, name)
    return config.replace(**changes) if changes else config


# -- evaluate ------------------------------------------------------------------------------


def _configure_evaluate(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--policy", default="heuristic",
        help="'heuristic' or the path of a saved policy (.joblib) (default heuristic)",
    )
    _add_task_arguments(parser)
    parser.add_argument("--episodes", type=_positive_int, default=125, help="number of episodes (default 125)")
    parser.add_argument("--json", action="store_true", help="print a JSON object instead of text")


def _evaluate(args: argparse.Namespace) -> int:
    from dogsim.evaluate import evaluate

    policy = load_policy(args.policy)
    result = evaluate(policy, args.sheep, args.episodes, args.seed, args.max_steps, config_from_args(args))
    summary = result.to_dict()
    summary["policy"] = args.policy
    if args.json:
        print(json.dumps(summary))
    else:
        print(result.summary().replace(f"policy {result.policy}", f"policy {args.policy}", 1))
    return 0


# -- simulate ------------------------------------------------------------------------------


def _configure_simulate(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--policy", default="heuristic", help="the dog (default heuristic)")
    _add_task_arguments(parser)
    parser.add_argument("--episode", type=_non_negative_int, default=0, help="episode index of the seed (default 0)")
    parser.add_argument("--plot", metavar="PNG", help="where to save the picture of the trajectories")
    parser.add_argument("--gif", metavar="GIF", help="where to save the episode as an animation (.gif)")
    parser.add_argument(
        "--every", type=_positive_int, default=2, help="animate every n-th step (default 2)"
    )
    parser.add_argument("--fps", type=_positive_int, default=20, help="frames per second of the animation (default 20)")
    parser.add_argument("--json", action="store_true", help="also print the outcome as JSON")


def _simulate(args: argparse.Namespace) -> int:
    if args.plot is None and args.gif is None:
        raise ValueError("give --plot PNG, --gif GIF or both: where to save the episode")
    if args.gif is not None and not args.gif.lower().endswith(".gif"):
        raise ValueError(f"--gif must end in .gif, got {args.gif!r}")
    policy = load_policy(args.policy)
    config = config_from_args(args)
    result = run(policy, args.sheep, seed=args.seed, episodes=[args.episode], config=config, record=True)
    assert result.recording is not None
    outcome = "success" if result.success[0] else "time-out"
    title = (
        f"{args.sheep} sheep, seed {args.seed}, episode {args.episode}: "
        f"{outcome} after {int(result.steps[0])} steps"
    )
    written = []
    if args.plot is not None:
        plt = pyplot()
        figure, ax = plt.subplots(figsize=(9, 7))
        plot_episode(result.recording, 0, config, ax=ax, title=title)
        figure.tight_layout()
        figure.savefig(args.plot, dpi=120)
        plt.close(figure)
        written.append(f"picture written to {args.plot}")
    if args.gif is not None:
        animate_episode(
            result.recording, args.gif, 0, config, every=args.every, fps=args.fps,
            title=f"{args.sheep} sheep, episode {args.episode}",
        )
        written.append(f"animation written to {args.gif}")
    record = {
        "n_sheep": args.sheep,
        "seed": args.seed,
        "episode": args.episode,
        "success": bool(result.success[0]),
        "steps": int(result.steps[0]),
        "plot": args.plot,
        "gif": args.gif,
    }
    print(json.dumps(record) if args.json else f"{title}; {', '.join(written)}")
    return 0


# -- train --------------------------------------------------------------------------------


def _configure_train(parser: argparse.ArgumentParser) -> None:
    from dogsim.demos import STOPPED_CHOICES
    from dogsim.encodings import ENCODINGS

    _add_task_arguments(parser, sheep_required=False)
    parser.add_argument("--demos", type=_positive_int, default=125, help="demonstration episodes (default 125)")
    parser.add_argument(
        "--curriculum", metavar="N[:DEMOS[:SPREAD]],...", default=None,
        help="train through stages of growing flocks instead (dogsim.bc.train_curriculum): e.g. 5,10,25 "
        "splits --demos over flocks of 5, 10 and 25 sheep; 5:10:20 gives a stage 10 demonstrations "
        "with the sheep starting within +-20; --dagger gives every stage that many DAgger rounds",
    )
    parser.add_argument(
        "--encoding", choices=sorted(ENCODINGS), default="thesis", help="what the policy observes (default thesis)"
    )
    parser.add_argument(
        "--epochs", type=_positive_int, default=None,
        help="training epochs on the demonstrations (default: 80 for the thesis encoding, 20 for the relative; dogsim.bc.DEFAULT_TRAINING)",
    )
    parser.add_argument(
        "--stopped", choices=STOPPED_CHOICES, default="keep",
        help="keep or skip the states where the expert stands still (default keep)",
    )
    parser.add_argument("--dagger", type=_non_negative_int, default=0, metavar="ROUNDS", help="DAgger rounds (default 0)")
    parser.add_argument(
        "--dagger-sheep", type=_positive_int, default=None, metavar="N",
        help="flock size of the learner's environment in DAgger (default --sheep)",
    )
    parser.add_argument(
        "--dagger-episodes", type=_positive_int, default=40, help="learner episodes per DAgger round (default 40)"
    )
    parser.add_argument("--dagger-epochs", type=_positive_int, default=5, help="epochs after each DAgger round (default 5)")
    parser.add_argument("--beta", type=argument_type(probability), default=0.0, help="DAgger's expert mixing probability (default 0)")
    parser.add_argument("-o", "--output", required=True, metavar="PATH", help="where to save the policy (.joblib)")
    parser.add_argument("--json", action="store_true", help="print a JSON summary instead of text")
    parser.add_argument("--quiet", action="store_true", help="no progress on stderr")


def _train(args: argparse.Namespace) -> int:
    import time

    from dogsim.bc import BCPolicy, dagger
    from dogsim.demos import collect_demonstrations

    if not args.output.endswith(".joblib"):
        raise ValueError(f"-o/--output must end in .joblib (what --policy loads), got {args.output!r}")
    started = time.perf_counter()
    config = config_from_args(args)

    def say(message: str) -> None:
        if not args.quiet:
            print(f"[dogsim train] {message}", file=sys.stderr, flush=True)

    if args.curriculum is not None:
        return _train_curriculum(args, config, say, started)
    if args.sheep is None:
        raise ValueError("--sheep is required (unless --curriculum gives the flock sizes)")

    demos = collect_demonstrations(
        args.sheep, args.demos, args.seed, encoding=args.encoding, stopped=args.stopped,
        config=config, max_steps=args.max_steps,
    )
    say(f"{len(demos)} labelled states from {args.demos} demonstrations with {args.sheep} sheep")
    policy = BCPolicy(encoding=args.encoding, max_iter=args.epochs, random_state=args.seed).fit(demos)
    say(f"trained {policy.n_iter_} epochs in {policy.fit_seconds_:.1f} s, log-loss {policy.loss_curve_[-1]:.4f}")
    history: list[dict[str, Any]] = []
    if args.dagger:
        result = dagger(
            policy, demos, rounds=args.dagger, n_sheep=args.dagger_sheep or args.sheep,
            episodes_per_round=args.dagger_episodes, epochs=args.dagger_epochs, seed=args.seed,
            beta=args.beta, stopped=args.stopped, config=config, max_steps=args.max_steps,
            progress=lambda h: say(
                f"DAgger round {h['round']}: learner success {h['success_rate']:.3f}, "
                f"{h['n_samples']} samples ({h['seconds']:.1f} s)"
            ),
        )
        policy, history = result.policy, result.history
    policy.save(args.output)
    summary = {
        "output": args.output,
        "encoding": args.encoding,
        "n_sheep": args.sheep,
        "demos": args.demos,
        "seed": args.seed,
        "n_samples": int(policy.n_samples_fit_),
        "epochs": int(policy.n_iter_),
        "dagger": history,
        "seconds": time.perf_counter() - started,
    }
    if args.json:
        print(json.dumps(summary))
    else:
        print(
            f"policy ({args.encoding} encoding, {policy.n_iter_} epochs, {args.dagger} DAgger rounds, "
            f"{policy.n_samples_fit_} samples) written to {args.output} in {summary['seconds']:.1f} s"
        )
    return 0


def _train_curriculum(args: argparse.Namespace, config: Any, say: Callable[[str], None], started: float) -> int:
    import time

    from dogsim.bc import BCPolicy, parse_curriculum, train_curriculum

    stages = parse_curriculum(args.curriculum, args.demos, args.dagger)
    policy = BCPolicy(encoding=args.encoding, max_iter=args.epochs, random_state=args.seed)
    result = train_curriculum(
        policy, stages, seed=args.seed, config=config, episodes_per_round=args.dagger_episodes,
        dagger_epochs=args.dagger_epochs, stopped=args.stopped, max_steps=args.max_steps,
        progress=lambda h: say(
            f"stage {h['stage']} ({h['n_sheep']} sheep): {h.get('kind', 'dagger')}, {h['n_samples']} samples "
            f"({h['seconds']:.1f} s)"
        ),
    )
    result.policy.save(args.output)
    summary = {
        "output": args.output,
        "encoding": args.encoding,
        "curriculum": [dataclasses.asdict(stage) for stage in stages],
        "seed": args.seed,
        "n_samples": int(result.policy.n_samples_fit_),
        "epochs": int(result.policy.n_iter_),
        "history": result.history,
        "seconds": time.perf_counter() - started,
    }
    if args.json:
        print(json.dumps(summary))
    else:
        print(
            f"policy ({args.encoding} encoding, curriculum {args.curriculum}, {result.policy.n_iter_} epochs, "
            f"{result.policy.n_samples_fit_} samples) written to {args.output} in {summary['seconds']:.1f} s"
        )
    return 0


#: subcommand name -> (configure(parser), handler(args) -> exit code, one-line help)
COMMANDS: dict[str, tuple[Callable[[argparse.ArgumentParser], None], Callable[[argparse.Namespace], int], str]] = {
    "evaluate": (_configure_evaluate, _evaluate, "success rate and steps to goal of a dog"),
    "simulate": (_configure_simulate, _simulate, "run one episode and draw its trajectories or animate it"),
    "train": (_configure_train, _train, "train a dog by behavioural cloning of the heuristic (and DAgger)"),
}


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every subcommand of :data:`COMMANDS`."""
    parser = argparse.ArgumentParser(
        prog="dogsim", description="The Strömbom shepherding simulator: evaluate, draw and train dogs."
    )
    commands = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name, (configure, handler, help_text) in COMMANDS.items():
        sub = commands.add_parser(name, help=help_text, description=help_text)
        configure(sub)
        sub.set_defaults(handler=handler)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit code (2 for bad input, like argparse)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    handler: Callable[[argparse.Namespace], Any] = args.handler
    try:
        return int(handler(args))
    except (ValueError, FileNotFoundError) as error:
        print(f"dogsim {args.command}: error: {error}", file=sys.stderr)
        return 2


__all__ = ["COMMANDS", "build_parser", "config_from_args", "load_policy", "main"]
