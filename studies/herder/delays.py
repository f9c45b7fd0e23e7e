"""Reaction delays recovered: a synthetic harem of known delays, and dogsim's own frame pairing.

The section "Reaction delays" of ``python -m studies.herder`` (:func:`run`). Methods:

Synthetic harem
    :func:`forcefit.synthetic.harem` with the mares answering the stallion 5 frames late
    (``herder_repulsion``), the other mares' headings 2 frames late (``synchronisation``), their
    centre 10 frames late (``centre_attraction``) and their neighbours at once (``repulsion``,
    ``attraction``: 0), 30 fps, at ``seeds`` (full: five, the thesis's 12 instances each). Every
    term's delay is estimated by :func:`forcefit.delays.estimate_delays` (candidates 0 ..
    ``max_delay`` frames for every term that reads others, shared coefficients per mare, the
    profile of the fit with a bootstrap over instances), and the mares' coefficients fitted at
    the estimated delays are compared with the truth (relative error of every non-zero true
    coefficient), beside the fit that ignores the delays (every delay 0).
dogsim's pairing
    :func:`dogsim.datasets.herding_trajectories` (the heuristic dog, Strömbom's sheep) with the
    recorded pairing (``"state"``: the dog moves first, so a sheep's step from frame t answers the
    dog of frame t + 1, a delay of -1 for the dog's term) and with the pairing the sheep
    responded to (``"response"``: delay 0), fitted with forcefit's sheep library on the heading
    target (pooled), candidates -3 .. 3 frames for every term, the profile of one minus the mean
    cosine of the cosine fit (``criterion="cosine"``).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from studies._common.cells import cached_cell, run_cells
from studies._common.output import digest, fmt, markdown_table

#: the synthetic harem's true delays (frames at 30 fps); attraction answers at once too
TRUE_DELAYS = {
    "herder_repulsion": 5,
    "repulsion": 0,
    "attraction": 0,
    "synchronisation": 2,
    "centre_attraction": 10,
}
#: the delay dogsim's recorded pairing puts on the dog's term (the dog moves first)
DOGSIM_SHIFT = -1

QUICK = {"seeds": [0, 1], "n_instances": 6, "max_delay": 12, "n_bootstrap": 20,
         "dog_episodes": 4, "dog_sheep": 25, "dog_steps": 150, "dog_bootstrap": 5}
FULL = {"seeds": [0, 1, 2, 3, 4], "n_instances": 12, "max_delay": 12, "n_bootstrap": 200,
        "dog_episodes": 12, "dog_sheep": 25, "dog_steps": 300, "dog_bootstrap": 30}
STUDY = "herder"


def _coefficient_errors(table: pd.DataFrame, truth: pd.DataFrame) -> dict[str, float]:
    merged = table.merge(truth, on=["individual", "term"], suffixes=("", "_true"))
    nonzero = merged[merged["value_true"] > 0]
    relative = np.abs(nonzero["value"] / nonzero["value_true"] - 1.0)
    zero = merged[merged["value_true"] == 0]
    return {
        "max_relative": float(relative.max()),
        "median_relative": float(relative.median()),
        "within_5_percent": float((relative < 0.05).mean()),
        "max_relative_term": str(nonzero.loc[relative.idxmax(), "term"]),
        "max_absolute_of_zero": float(np.abs(zero["value"]).max()) if len(zero) else 0.0,
    }


def harem_cell(spec: dict[str, Any], path: str) -> dict[str, Any]:
    """One seed of the synthetic harem: delays estimated, coefficients at them and at 0."""

    def compute() -> dict[str, Any]:
        from forcefit import synthetic
        from forcefit.delays import estimate_delays, with_delays
        from forcefit.library import harem
        from forcefit.model import ForceModel

        durations = None if spec["duration"] is None else [spec["duration"]] * spec["n_instances"]
        data, truth = synthetic.harem(
            n_instances=spec["n_instances"], seed=spec["seed"], delays=spec["true"], durations=durations
        )
        library = harem(width=1.0)
        fit = estimate_delays(
            data, library, range(0, spec["max_delay"] + 1), grouping="shared",
            n_bootstrap=spec["n_bootstrap"], seed=spec["seed"],
        )
        at_zero = ForceModel(harem(width=1.0), grouping="shared").fit(data)
        at_truth = ForceModel(with_delays(harem(width=1.0), spec["true"]), grouping="shared").fit(data)
        return {
            "estimated": fit.delays,
            "intervals": {r["term"]: [int(r["low"]), int(r["high"])] for r in fit.intervals.to_dict("records")},
            "agreement": {r["term"]: float(r["agreement"]) for r in fit.intervals.to_dict("records")},
            "profile": fit.profile[["term", "delay", "rss", "delta_rss"]].to_dict("records"),
            "n_rows": fit.n_rows,
            "sweeps": fit.sweeps,
            "coefficient_error": _coefficient_errors(fit.table(), truth.shared),
            "coefficient_error_at_zero_delays": _coefficient_errors(at_zero.coefficients_, truth.shared),
            "coefficient_error_at_true_delays": _coefficient_errors(at_truth.coefficients_, truth.shared),
        }

    return cached_cell(Path(path), spec, compute)


def dogsim_cell(spec: dict[str, Any], path: str) -> dict[str, Any]:
    """dogsim's trajectories in both pairings, every sheep term's delay estimated."""

    def compute() -> dict[str, Any]:
        from dogsim.datasets import herding_trajectories
        from dogsim.flock import FlockParams
        from forcefit.delays import estimate_delays
        from forcefit.library import sheep

        params = FlockParams()
        out: dict[str, Any] = {}
        for pairing in ("state", "response"):
            data = herding_trajectories(
                spec["n_sheep"], spec["n_episodes"], spec["max_steps"], spec["seed"], pairing=pairing
            )
            fit = estimate_delays(
                data, sheep(r_a=params.r_a, r_s=params.r_s, n_neighbours=params.n_neighbours),
                range(-3, 4), target="heading", grouping="pooled", min_speed=0.5,
                min_displacement=0.0, n_bootstrap=spec["n_bootstrap"], seed=spec["seed"],
                fit_model=False,
            )
            out[pairing] = {
                "estimated": fit.delays,
                "intervals": {r["term"]: [int(r["low"]), int(r["high"])] for r in fit.intervals.to_dict("records")},
                "profile": fit.profile[["term", "delay", "rss", "delta_rss"]].to_dict("records"),
                "n_rows": fit.n_rows,
            }
        return out

    return cached_cell(Path(path), spec, compute)


def _figure(out: Path, seeds: dict[str, dict[str, Any]], dog: dict[str, Any]) -> str:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    terms = list(TRUE_DELAYS)
    fig, axes = plt.subplots(1, len(terms) + 1, figsize=(3.0 * (len(terms) + 1), 3.0))
    for ax, term in zip(axes, terms, strict=False):
        for seed, cell in seeds.items():
            prof = pd.DataFrame(cell["profile"])
            prof = prof[prof["term"] == term]
            ax.plot(prof["delay"], prof["delta_rss"], marker=".", lw=1, label=f"seed {seed}")
        ax.axvline(TRUE_DELAYS[term], color="k", ls="--", lw=0.8)
        ax.set_yscale("symlog", linthresh=1e-2)
        ax.set_ylim(bottom=0.0)
        ax.set_title(term, fontsize=9)
        ax.set_xlabel("delay (frames)")
    axes[0].set_ylabel("RSS above its minimum")
    axes[0].legend(fontsize=6)
    ax = axes[-1]
    for pairing, cell in dog.items():
        prof = pd.DataFrame(cell["profile"])
        prof = prof[prof["term"] == "dog_repulsion"]
        ax.plot(prof["delay"], prof["delta_rss"], marker=".", lw=1, label=f"pairing {pairing}")
    ax.axvline(DOGSIM_SHIFT, color="k", ls="--", lw=0.8)
    ax.set_yscale("symlog", linthresh=1e-4)
    ax.set_ylim(bottom=0.0)
    ax.set_title("dogsim: dog_repulsion", fontsize=9)
    ax.set_xlabel("delay (frames)")
    ax.legend(fontsize=6)
    fig.tight_layout()
    name = "delay_profiles.png"
    fig.savefig(out / name, dpi=110)
    plt.close(fig)
    return name


def run(out: Path, quick: bool, n_jobs: int = 1, progress: Any = None, sizes: dict[str, Any] | None = None) -> dict[str, Any]:
    """Run the delays section; returns ``{"summary": ..., "markdown": ...}``.

    Parameters
    ----------
    out : Path
        Where the figure and the cached cells go (``out / "cache" / "delays"``).
    quick : bool
        Reduced sizes (:data:`QUICK`) instead of the real ones (:data:`FULL`).
    n_jobs : int
        Workers for the seeds.
    progress : studies._common.progress.Progress, optional
        Its ``verbose`` decides whether cells are reported.
    sizes : dict, optional
        Overrides of the sizes (tests use tiny ones).
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    cache = out / "cache" / "delays"
    cache.mkdir(parents=True, exist_ok=True)
    size = {**(QUICK if quick else FULL), **(sizes or {})}
    verbose = bool(getattr(progress, "verbose", False)) if progress is not None else False
    specs = [
        {"seed": int(s), "n_instances": size["n_instances"], "duration": size.get("duration"),
         "max_delay": size["max_delay"],
         "n_bootstrap": size["n_bootstrap"], "true": TRUE_DELAYS, "version": 2}
        for s in size["seeds"]
    ]
    harem_args = [(spec, str(cache / f"harem_seed{spec['seed']}_{digest(spec)}.json")) for spec in specs]
    dog_spec = {"n_sheep": size["dog_sheep"], "n_episodes": size["dog_episodes"],
                "max_steps": size["dog_steps"], "seed": 0, "n_bootstrap": size["dog_bootstrap"]}
    cells = run_cells(
        STUDY, harem_cell, harem_args, n_jobs, verbose, "delays: synthetic harem",
        lambda r: f"seed {r['key']['seed']}: {r['estimated']}",
    )
    dog_cell = run_cells(
        STUDY, dogsim_cell, [(dog_spec, str(cache / f"dogsim_{digest(dog_spec)}.json"))], 1, verbose,
        "delays: dogsim pairing", lambda r: f"state {r['state']['estimated']}",
    )[0]
    seeds = {str(c["key"]["seed"]): c for c in cells}
    dog = {p: dog_cell[p] for p in ("state", "response")}

    recovered = {t: int(sum(c["estimated"][t] == d for c in cells)) for t, d in TRUE_DELAYS.items()}
    dog_estimate = dog["state"]["estimated"]["dog_repulsion"]
    dog_shift = dog_estimate - dog["response"]["estimated"]["dog_repulsion"]
    summary = {
        "true": dict(TRUE_DELAYS),
        "n_seeds": len(cells),
        "seeds": {
            s: {
                "estimated": c["estimated"],
                "intervals": c["intervals"],
                "agreement": c["agreement"],
                "coefficient_error": c["coefficient_error"],
                "coefficient_error_at_zero_delays": c["coefficient_error_at_zero_delays"],
                "coefficient_error_at_true_delays": c["coefficient_error_at_true_delays"],
                "n_rows": c["n_rows"],
            }
            for s, c in seeds.items()
        },
        "recovered_exactly": recovered,
        "every_delay_recovered_in_4_of_5": bool(all(n >= min(4, len(cells)) for n in recovered.values())),
        "max_coefficient_error": max(c["coefficient_error"]["max_relative"] for c in cells),
        "max_coefficient_error_at_true_delays": max(
            c["coefficient_error_at_true_delays"]["max_relative"] for c in cells
        ),
        "dogsim": {
            "true_shift": DOGSIM_SHIFT,
            "state": dog["state"]["estimated"],
            "state_intervals": dog["state"]["intervals"],
            "response": dog["response"]["estimated"],
            "response_intervals": dog["response"]["intervals"],
            "dog_shift": int(dog_shift),
            "found": bool(dog_estimate == DOGSIM_SHIFT and dog_shift == DOGSIM_SHIFT),
        },
    }
    figure = _figure(out, seeds, dog)

    rows = []
    for s, c in seeds.items():
        for t, d in TRUE_DELAYS.items():
            lo, hi = c["intervals"][t]
            rows.append({"seed": s, "term": t, "true": d, "estimated": c["estimated"][t],
                         "interval": f"[{lo}, {hi}]", "bootstrap agreement": fmt(c["agreement"][t], 2)})
    delay_table = pd.DataFrame(rows)
    coef_rows = [
        {"seed": s,
         "max rel. error (estimated delays)": fmt(c["coefficient_error"]["max_relative"]),
         "term": c["coefficient_error"]["max_relative_term"],
         "median": fmt(c["coefficient_error"]["median_relative"]),
         "within 5 %": fmt(c["coefficient_error"]["within_5_percent"], 2),
         "max (true delays)": fmt(c["coefficient_error_at_true_delays"]["max_relative"]),
         "within 5 % (true delays)": fmt(c["coefficient_error_at_true_delays"]["within_5_percent"], 2),
         "max rel. error (all delays 0)": fmt(c["coefficient_error_at_zero_delays"]["max_relative"]),
         "median (all delays 0)": fmt(c["coefficient_error_at_zero_delays"]["median_relative"])}
        for s, c in seeds.items()
    ]
    dog_rows = [
        {"pairing": p, **{t: f"{d} [{dog[p]['intervals'][t][0]}, {dog[p]['intervals'][t][1]}]"
                          for t, d in dog[p]["estimated"].items()}, "rows": dog[p]["n_rows"]}
        for p in ("state", "response")
    ]
    n = len(cells)
    markdown = "\n".join([  # the study puts it under its heading "Reaction delays"
        f"A synthetic harem (30 fps, {size['n_instances']} instances per seed, {n} seeds) whose mares "
        "answer the stallion 5 frames late, the other mares' headings 2 frames late, their centre "
        "10 frames late and their neighbours at once; every term's delay estimated by "
        "`forcefit.delays.estimate_delays` (candidates 0 .. "
        f"{size['max_delay']} frames, profile of the fit, {size['n_bootstrap']} bootstrap "
        "replicates over instances for the interval).",
        "",
        "Exact recoveries per term: " + ", ".join(f"{t} {k}/{n}" for t, k in recovered.items()) + ".",
        "",
        markdown_table(delay_table),
        "",
        "The mares' coefficients fitted at the estimated delays against the truth (relative error "
        "of every non-zero true coefficient, and the fraction of them within 5 %), beside the fit "
        "at the true delays (what the estimator itself can reach on these data) and the fit that "
        "ignores the delays:",
        "",
        markdown_table(pd.DataFrame(coef_rows)),
        "",
        f"dogsim ({dog_spec['n_episodes']} episodes of the heuristic dog, {dog_spec['n_sheep']} sheep, "
        f"{dog_spec['max_steps']} steps; heading target, pooled; estimate [bootstrap interval]): the "
        f"recorded pairing puts the dog's term at {dog_estimate} frame(s), the responded pairing at "
        f"{dog['response']['estimated']['dog_repulsion']}: a shift of {int(dog_shift)} "
        f"(the simulator's update order makes it {DOGSIM_SHIFT}).",
        "",
        markdown_table(pd.DataFrame(dog_rows)),
        "",
        f"![the profile of the fit against the delay for each term]({figure})",
        "",
        "*The residual sum of squares above its minimum against each term's delay, the other "
        "terms at their estimates (dashed: the truth); last panel, dogsim's dog term in both "
        "pairings (one minus the mean cosine of the heading fit, above its minimum).*",
        "",
    ])
    (out / "delays_summary.json").write_text(json.dumps(summary, indent=1))
    return {"summary": summary, "markdown": markdown}


if __name__ == "__main__":  # pragma: no cover - python -m studies.herder.delays [DIR] [--full]
    import sys

    paths = [a for a in sys.argv[1:] if not a.startswith("--")]
    result = run(Path(paths[0] if paths else "results/herder"), quick="--full" not in sys.argv)
    print(result["markdown"])
