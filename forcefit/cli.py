"""The ``forcefit`` command line: fit force models to a long CSV, list terms, evaluate fits.

::

    forcefit fit DATA.csv --library harem --grouping shared -o coefficients.csv
    forcefit fit DATA.csv --library herder -o herder.csv   # the herder's rows, threshold row
    forcefit fit DATA.csv --grouping shared --delays 0:10   # reaction delays estimated first
    forcefit terms
    forcefit evaluate DATA.csv --coefficients coefficients.csv --library harem --json

The long CSV has the columns ``instance,frame,id,role,x,y`` (role ``herder`` or ``follower``) and
optionally ``fps``; see the README and :func:`forcefit.data.read_csv`. Smoothing is opt-in (``--lowpass HZ``): data users bring are
often filtered already.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from forcefit.data import MissingDataWarning, TrajectorySet, read_csv
from forcefit.data.reading import describe_reading
from forcefit.herding import Chase, Collect, Drive
from forcefit.library import PRESETS, ForceLibrary, herder
from forcefit.metrics import mean_directional_error
from forcefit.model import ForceModel
from forcefit.regressors import (
    NonNegativeElasticNet,
    NonNegativeLasso,
    NonNegativeLeastSquares,
    NonNegativeRidge,
)
from forcefit.terms import BUILTIN_TERMS
from forcefit.validation import number

REGRESSORS = ("nnls", "ridge", "lasso", "elasticnet")


def make_regressor(name: str, alpha: float | None = None, l1_ratio: float = 0.5) -> Any:
    """The regressor named on the command line (``nnls``, ``ridge``, ``lasso``, ``elasticnet``)."""
    if name == "nnls":
        if alpha not in (None, 0, 0.0):
            raise ValueError(f"--alpha applies to ridge, lasso and elasticnet, not nnls (got {alpha})")
        return NonNegativeLeastSquares()
    a = 1.0 if alpha is None else float(alpha)
    if name == "ridge":
        return NonNegativeRidge(alpha=a)
    if name == "lasso":
        return NonNegativeLasso(alpha=a)
    if name == "elasticnet":
        return NonNegativeElasticNet(alpha=a, l1_ratio=l1_ratio)
    raise ValueError(f"unknown regressor {name!r}; expected one of {list(REGRESSORS)}")


def make_library(name: str, width: float = 0.0) -> ForceLibrary:
    """A preset library by name; ``width`` > 0 gives the harem's zones (or the herder's switch)
    soft edges."""
    if name not in PRESETS:
        raise ValueError(f"unknown library {name!r}; expected one of {sorted(PRESETS)}")
    number(0, kind="a non-negative number of body lengths")(width, "--width")
    if width > 0:
        if name not in ("harem", "herder"):
            raise ValueError(
                f"--width applies to the harem library's zones and the herder's switch, not to {name!r}"
            )
        return PRESETS[name](width=width)
    return PRESETS[name]()


def _parse_goal(text: str | None) -> tuple[float, float] | None:
    if text is None:
        return None
    try:
        x, y = (float(v) for v in text.split(","))
    except ValueError:
        raise ValueError(f"--goal must be X,Y (two numbers), got {text!r}") from None
    return x, y


def fit_herder_table(args: argparse.Namespace, data: TrajectorySet) -> tuple[pd.DataFrame, dict[str, Any]]:
    """``forcefit fit --library herder``: the herder's coefficients, threshold and offsets."""
    from forcefit.nonlinear.herder import fit_herder  # casadi: loaded only when asked for

    width = 1.0 if not args.width else float(args.width)
    library = herder(switch=args.switch, goal=_parse_goal(args.goal), width=width)
    fit = fit_herder(
        data,
        library,
        args.grouping,
        min_speed=args.min_speed,
        min_displacement=args.min_displacement,
    )
    summary = {
        "library": "herder",
        "switch": args.switch,
        "goal": args.goal,
        "parameters": fit.parameters,
        "switch_range": {k: list(v) for k, v in fit.switch.items()},
        "status": fit.radii_fit.status,
        "coefficients": fit.table.drop(columns=["identified"]).to_dict(orient="records"),
    }
    return fit.table, summary


def load_data(path: str, *, fps: float | None, lowpass: float | None) -> TrajectorySet:
    """Read a long CSV, optionally low-pass filtered."""
    if not Path(path).exists():
        raise FileNotFoundError(f"data file {path!r} does not exist")
    data = read_csv(path, fps=fps)
    if lowpass is not None:
        from forcefit.preprocess import lowpass as butterworth

        data = data.map(lambda t: butterworth(t, cutoff=lowpass))
    return data


def _default_target(library: str) -> str:
    return "heading" if library == "sheep" else "velocity"


def model_spec_path(coefficients: str | Path) -> Path:
    """Where ``forcefit fit -o FILE.csv`` records the model that the coefficients belong to."""
    return Path(coefficients).with_suffix(".model.json")


def _resolve_model_options(args: argparse.Namespace, spec: dict[str, Any] | None) -> None:
    """Fill --library, --width and --target from a recorded model spec (or the defaults);
    refuse options that contradict the spec."""
    defaults = {"library": "harem", "width": 0.0}
    for key in ("library", "width", "target"):
        given = getattr(args, key)
        if spec is not None and key in spec:
            if given is not None and given != spec[key]:
                raise ValueError(
                    f"the coefficients were fitted with --{key} {spec[key]}, not {given}; "
                    f"drop --{key} or pass {spec[key]} ({model_spec_path(args.coefficients)})"
                )
            setattr(args, key, spec[key])
        elif given is None:
            setattr(args, key, defaults.get(key))
    if args.target is None:
        args.target = _default_target(args.library)


def _fit_summary(model: ForceModel, data: TrajectorySet, seconds: float) -> dict[str, Any]:
    table = model.coefficients_
    return {
        "grouping": model.grouping,
        "target": model.target,
        "terms": list(model.terms_),
        "n_fits": len(model.groups_),
        "n_rows": int(np.sum(model.n_rows_)),
        "n_instances": len(data),
        "seconds": seconds,
        "score": model.score(data),
        "coefficients": table.drop(columns=["identified"]).to_dict(orient="records"),
        "reading": model.reading_.to_dict(orient="records"),
    }


def cmd_fit(args: argparse.Namespace) -> int:
    _resolve_model_options(args, None)
    with warnings.catch_warnings():
        # what reading left out is part of the fit's output below (model.reading_)
        warnings.simplefilter("ignore", MissingDataWarning)
        data = load_data(args.data, fps=args.fps, lowpass=args.lowpass)
    if args.library == "herder":
        if args.target != "velocity" or args.regressor != "nnls":
            raise ValueError("--library herder fits the herder's velocities by NNLS (--target velocity, --regressor nnls)")
        table, summary = fit_herder_table(args, data)
        if args.output:
            table[["instance", "individual", "term", "value"]].to_csv(args.output, index=False)
        if args.json:
            print(json.dumps(summary, indent=2, default=float))
        else:
            print(table.to_string(index=False))
            if args.output:
                print(f"coefficients written to {args.output}")
        return 0
    elif args.switch != "spread" or args.goal is not None:
        raise ValueError("--switch and --goal apply to --library herder only")
    target = args.target
    library = make_library(args.library, args.width)
    delays = None
    if args.delays is not None:
        from forcefit.delays import estimate_delays

        low, high = _delay_range(args.delays)
        delays = estimate_delays(
            data, library, range(low, high + 1), target=target, grouping=args.grouping,
            min_speed=args.min_speed, min_displacement=args.min_displacement,
            n_bootstrap=args.bootstrap, seed=0, fit_model=False,
        )
        library = delays.library
    model = ForceModel(
        library=library,
        regressor=make_regressor(args.regressor, args.alpha, args.l1_ratio),
        grouping=args.grouping,
        target=target,
        min_speed=args.min_speed,
        min_displacement=args.min_displacement,
    )
    start = time.perf_counter()
    model.fit(data)
    seconds = time.perf_counter() - start
    table = model.coefficients_
    columns = ["instance", "individual", "term", "value"]
    if delays is not None:  # each term's estimated delay and interval beside its coefficients
        delays.model = model
        table = delays.table()
        columns += ["delay", "delay_low", "delay_high"]
    if args.output:
        table[columns].to_csv(args.output, index=False)
        spec = {
            "library": args.library,
            "width": args.width,
            "target": target,
            "grouping": args.grouping,
            "terms": list(model.terms_),
        }
        if delays is not None:
            spec["delays"] = delays.delays
        model_spec_path(args.output).write_text(json.dumps(spec, indent=2) + "\n")
    if args.json:
        summary = _fit_summary(model, data, seconds)
        if delays is not None:
            summary["delays"] = delays.intervals.to_dict(orient="records")
        print(json.dumps(summary, indent=2))
    else:
        if delays is not None:
            print(f"reaction delays (frames; {args.bootstrap} bootstrap replicates over instances):")
            print(delays.intervals.to_string(index=False))
        print(model)
        print(f"score ({'velocity R²' if target == 'velocity' else '1 - directional error'}): "
              f"{model.score(data):.4f}; {len(model.groups_)} fit(s) in {seconds:.3f} s")
        if not model.reading_.empty:
            print(f"\nreading: {describe_reading(model.reading_)}")
            print(model.reading_.drop(columns="source").to_string(index=False))
        if args.output:
            print(f"coefficients written to {args.output}")
    return 0


def _delay_range(text: str) -> tuple[int, int]:
    try:
        low, high = (int(v) for v in text.split(":"))
    except ValueError:
        raise ValueError(f"--delays must be LOW:HIGH (integer frames), got {text!r}") from None
    if low > high:
        raise ValueError(f"--delays must be LOW:HIGH with LOW <= HIGH, got {text!r}")
    return low, high


def cmd_terms(args: argparse.Namespace) -> int:
    rows = []
    for cls in (*BUILTIN_TERMS.values(), Collect, Drive, Chase):
        term = cls()
        info = term.describe()
        rows.append(info)
    if args.json:
        print(json.dumps(rows, indent=2, default=str))
        return 0
    for info in rows:
        params = ", ".join(f"{k}={v!r}" for k, v in info["parameters"].items()) or "-"
        herder = " (needs a herder)" if info["requires_herder"] else ""
        print(f"{info['class']:<22} name={info['name']:<18} {params}{herder}")
        print(f"    {info['summary']}")
    print("\npresets: " + ", ".join(f"{n}: {list(f().names)}" for n, f in sorted(PRESETS.items())))
    return 0


def cmd_evaluate(args: argparse.Namespace) -> int:
    spec = None
    if args.coefficients and model_spec_path(args.coefficients).is_file():
        spec = json.loads(model_spec_path(args.coefficients).read_text())
    _resolve_model_options(args, spec)
    if args.library == "herder":
        raise ValueError(
            "forcefit evaluate rolls the followers forward; the herder library fits the herder's "
            "rows (fit it with 'forcefit fit --library herder', simulate it with dogsim.fitted)"
        )
    data = load_data(args.data, fps=args.fps, lowpass=args.lowpass)
    target = args.target
    library = make_library(args.library, args.width)
    if args.coefficients:
        table = pd.read_csv(args.coefficients, dtype={"instance": str, "individual": str})
        model = ForceModel.from_coefficients(
            table,
            library=library,
            target=target,
            min_speed=args.min_speed,
            min_displacement=args.min_displacement,
        )
        source = args.coefficients
    else:
        model = ForceModel(
            library=library,
            regressor=make_regressor(args.regressor, args.alpha, args.l1_ratio),
            grouping=args.grouping,
            target=target,
            min_speed=args.min_speed,
            min_displacement=args.min_displacement,
        ).fit(data)
        source = "fitted on the same data (in-sample)"
    rollouts = model.simulate(data, mode=args.mode)
    records = []
    for r in rollouts:
        err = r.directional_error()
        for n, ident in enumerate(r.ids):
            if not r.rolled[n]:
                continue
            e = err[:, n]
            records.append(
                {
                    "instance": r.instance,
                    "individual": ident,
                    "rmse": float(r.rmse()[n]),
                    "directional_error": float(np.nanmean(e)) if np.isfinite(e).any() else float("nan"),
                }
            )
    table = pd.DataFrame(records)
    if table.empty:
        raise ValueError("no follower of the data has coefficients in this model")
    v_model = np.concatenate([r.simulated_velocity[r.moving & r.rolled] for r in rollouts])
    v_data = np.concatenate([r.observed_velocity[r.moving & r.rolled] for r in rollouts])
    summary = {
        "coefficients": source,
        "mode": args.mode,
        "n_rollouts": len(table),
        "rmse_mean": float(table["rmse"].mean()),
        "rmse_sd": float(table["rmse"].std(ddof=1)) if len(table) > 1 else 0.0,
        "directional_error_mean": mean_directional_error(v_model, v_data),
        "score": model.score(data),
        "per_individual": table.to_dict(orient="records"),
    }
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(table.to_string(index=False, float_format=lambda v: f"{v:.3f}"))
        print(
            f"\nRMSE {summary['rmse_mean']:.3f} ± {summary['rmse_sd']:.3f} (mean ± SD over "
            f"{len(table)} rollouts); directional error {summary['directional_error_mean']:.4f}"
        )
    return 0


def _add_data_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("data", help="long CSV: instance,frame,id,role,x,y[,fps]")
    p.add_argument("--library", default=None, choices=sorted(PRESETS),
                   help="preset library (default harem)")
    p.add_argument("--width", type=float, default=None, metavar="BL",
                   help="soft zone edges of this width for the harem library "
                        "(default 0: the thesis's hard edges)")
    p.add_argument("--target", choices=("velocity", "heading"), default=None,
                   help="fit target (default: velocity for harem, heading for sheep)")
    p.add_argument("--fps", type=float, default=None, help="frame rate, if the CSV has no fps column")
    p.add_argument("--lowpass", type=float, default=None, metavar="HZ",
                   help="Butterworth low-pass cutoff in Hz (off by default)")
    p.add_argument("--min-speed", type=float, default=None, help="slowest fitted speed, units/s")
    p.add_argument("--min-displacement", type=float, default=2.0,
                   help="individuals that move less than this in an instance are left out (2 BL)")


def _add_fit_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--grouping", default="specific", choices=("specific", "shared", "pooled"))
    p.add_argument("--regressor", default="nnls", choices=REGRESSORS)
    p.add_argument("--alpha", type=float, default=None, help="regularisation strength")
    p.add_argument("--l1-ratio", type=float, default=0.5, help="elastic-net mixing")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="forcefit", description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("fit", help="fit a force model and write its coefficients")
    _add_data_options(p)
    _add_fit_options(p)
    p.add_argument("-o", "--output", default=None,
                   help="write the tidy coefficient table here (and the model's library, width "
                        "and target beside it, FILE.model.json, which evaluate reads)")
    p.add_argument("--json", action="store_true", help="print a JSON summary")
    p.add_argument("--switch", default="spread", choices=("spread", "rear_distance"),
                   help="--library herder: the quantity the herder's switch reads (the furthest "
                        "follower's distance from the centre, or the herder's from the rearmost)")
    p.add_argument("--goal", default=None, metavar="X,Y",
                   help="--library herder: where the herder drives to, if known (else behind is "
                        "relative to the group's direction of motion)")
    p.add_argument("--delays", default=None, metavar="LOW:HIGH",
                   help="estimate every term's reaction delay among LOW..HIGH frames first "
                        "(forcefit.delays), fit at the estimates, and report them beside the "
                        "coefficients")
    p.add_argument("--bootstrap", type=int, default=100, metavar="N",
                   help="--delays: bootstrap replicates over instances for the intervals")
    p.set_defaults(func=cmd_fit)

    p = sub.add_parser("terms", help="list the built-in force terms")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_terms)

    p = sub.add_parser("evaluate", help="rollout RMSE and directional error of a model on data")
    _add_data_options(p)
    _add_fit_options(p)
    p.add_argument("--coefficients", default=None,
                   help="coefficient table written by 'forcefit fit -o' (else fit in-sample); "
                        "its FILE.model.json sets --library, --width and --target")
    p.add_argument("--mode", default="together", choices=("together", "one"),
                   help="roll all followers together, or each alone with the others from data")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_evaluate)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except BrokenPipeError:  # output piped into head & co.
        sys.stderr.close()
        return 0
    except (ValueError, FileNotFoundError, KeyError) as exc:
        message = exc.args[0] if isinstance(exc, KeyError) and exc.args else exc
        print(f"forcefit {args.command}: error: {message}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
