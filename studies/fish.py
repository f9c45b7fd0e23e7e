"""A species nobody here recorded: zebrafish tracked with idtracker.ai (issue 6, part 5).

::

    python -m studies.fish [--data FILE.npy] [--out DIR] [--quick] [--cutoff HZ] [--arena SHAPE] ...

Without ``--data`` the study reads the eight zebrafish of ``trajectorytools``
(:func:`forcefit.datasets.zebrafish_path`; ``pip install 'herding[fish]'``). With forcefit's
public API only, it reads the file (:func:`forcefit.data.read_idtracker`), chooses the low-pass
cut-off (:func:`forcefit.preprocess.residual_cutoff`), cuts the recording into contiguous blocks
(:func:`forcefit.splitters.contiguous_blocks`) preprocessed each on its own, estimates the arena
(:func:`forcefit.arena.estimate_arena`; its wall is a term of the library), and judges a library
of inertia, repulsion, attraction, synchronisation, centre attraction and the wall against
inertia alone by nested cross-validation over the blocks
(:func:`forcefit.search.nested_cross_validation`: radii and grouping chosen by
:class:`forcefit.search.RadiusSearch` without the block that scores them; thesis eq. 4.9 one
step ahead). The final model has the radii chosen on all blocks. ``compare`` also runs the
other target, wall and arena source, each changed alone (``variants``; not in quick mode).
Over a horizon (:mod:`forcefit.forecast`): every fold's models (inertia alone, the typed terms
with the wall, and interaction kernels of :mod:`forcefit.kernels` with the wall) roll each fish
forward alone from every frame of the held-out block, its neighbours from the data, and are
scored on the heading change at 0.1-1 s and the left/right turn over 1 s. Without ``--data``
the study also runs the 15-fish recording of trajectorytools (``second``; not in quick mode).
``--data`` takes an idtracker.ai file or a bare positions array (``--fps``, ``--body-length``).
The study follows the contract of :mod:`studies._common`: its command line is made from
:class:`FishConfig`. Files in ``--out``: ``summary.json``, ``run.json``, ``folds.csv``,
``per_fish.csv``, ``coefficients.csv``, ``selection.csv``, ``cutoff.csv``, ``horizon_errors.csv``,
``turns.csv``, ``kernels.csv`` (the 15-fish recording's with the prefix ``fish15_``), ``arena.png``,
``coefficients.png``, ``errors.png``, ``cutoff.png``, ``kernels.png``, ``horizon.png``,
``turns.png``, ``report.md``. The method and the
results: ``docs/studies/fish.md``.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import pandas as pd
from matplotlib import colormaps
from matplotlib.figure import Figure
from scipy.stats import sem

from forcefit import validation
from forcefit.arena import Arena, estimate_arena, plot_arena
from forcefit.data import Trajectories, TrajectorySet, from_arrays, read_idtracker
from forcefit.datasets import zebrafish_path
from forcefit.forecast import HORIZONS, Forecast, forecast_headings, heading_errors, turn_accuracy
from forcefit.kernels import Kernel, KernelFit, fit_kernels, kernel_library, plot_kernels
from forcefit.library import ForceLibrary
from forcefit.model import ForceModel
from forcefit.preprocess import (
    CutoffChoice,
    complete_pieces,
    lowpass,
    residual_cutoff,
    to_body_lengths,
)
from forcefit.search import (
    BlockDesigns,
    NestedCrossValidation,
    RadiusSearch,
    nested_cross_validation,
)
from forcefit.selection import tie_parameters
from forcefit.splitters import contiguous_blocks
from forcefit.terms import (
    CentreAttraction,
    Inertia,
    NeighbourAttraction,
    NeighbourRepulsion,
    Synchronisation,
)
from studies._common import (
    Progress,
    Result,
    StudyConfig,
    StudyDefinition,
    finish,
    integer_at_least,
    items_of,
    json_ready,
    non_negative_int,
    non_negative_number,
    optional,
    positive_number,
    positive_numbers,
    setting,
    start,
)

#: zone-radius grids searched by default (body lengths). Zebrafish shoal at nearest-neighbour
#: distances of about 1-2 BL; the zebrafish arena is about 13 BL across.
REPULSION_GRID = (0.5, 1.0, 1.5, 2.0)
ATTRACTION_GRID = (3.0, 5.0, 8.0, 12.0)
SYNCHRONISATION_GRID = (1.0, 2.0, 4.0, 8.0)
WALL_GRID = (0.25, 0.5, 1.0, 2.0)
#: coefficient groupings searched: one vector per fish, or one for the whole group
GROUPINGS = ("shared", "pooled")
#: the radii in summary.json, and the library parameter each one is
RADII = {
    "repulsion": "repulsion__radius",
    "attraction_inner": "attraction__inner",
    "attraction_outer": "attraction__outer",
    "synchronisation": "synchronisation__radius",
    "wall_distance": "wall__distance",
}
#: the models forecast over a horizon: inertia alone, the typed terms with the wall, the kernels
#: with the wall
MODELS = ("inertia", "typed", "kernel")
#: knots (BL) of the fish's kernels (hats; 0 beyond the last): the neighbours' offsets, finer
#: where zebrafish swim (nearest neighbours at 1-2 BL), and their headings (alignment)
NEIGHBOUR_KNOTS = (0.0, 0.5, 1.0, 1.5, 2.0, 3.0, 4.0, 6.0, 8.0)
ALIGNMENT_KNOTS = (0.0, 1.0, 2.0, 4.0, 8.0)
#: smoothness penalties the kernels choose from by cross-validation over blocks
KERNEL_SMOOTHNESS = (0.001, 0.01, 0.1, 1.0, 10.0)
#: the second bundled recording (fish in it), run beside the first without --data
SECOND = 15
#: the radius grids by name (config field), and the library parameter each one searches
GRIDS = {"repulsion": "repulsion__radius", "attraction": "attraction__outer",
         "synchronisation": "synchronisation__radius", "wall": "wall__distance"}


# -- data -----------------------------------------------------------------------------------------
def load_recording(
    path: str | Path, *, body_length: float | None = None, fps: float | None = None
) -> Trajectories:
    """Read an idtracker.ai trajectories file, or a bare ``.npy`` array of positions of shape
    (n_frames, n_animals, 2) with ``fps`` and ``body_length`` given (:func:`forcefit.data.from_arrays`),
    in pixels, no herder, and check that the study can use it: a body length (the file's unless
    given, in pixels) and at least two animals."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"data file {str(path)!r} does not exist")
    try:
        bare = np.load(path, allow_pickle=False)  # a plain array; a pickled dictionary refuses
    except (ValueError, OSError, EOFError):
        bare = None
    if isinstance(bare, np.ndarray) and bare.dtype.kind in "fiu":
        if bare.ndim != 3 or bare.shape[-1] != 2:
            raise ValueError(f"{path.name} holds an array of shape {bare.shape}; a positions array must "
                             "have shape (n_frames, n_animals, 2)")
        if fps is None or body_length is None:
            raise ValueError(f"{path.name} is a bare positions array {bare.shape}, without a frame rate "
                             "or a body length: give --fps and --body-length PX")
        traj = from_arrays(bare.astype(float), fps, instance=path.stem, units="px", body_length=body_length)
    else:
        traj = read_idtracker(path, fps=fps)  # raises ValueError naming a file it cannot read
    if body_length is not None:
        traj = traj.replace(body_length=body_length)
    if traj.body_length is None:
        raise ValueError(
            f"{path.name} has no usable body_length (idtracker.ai could not estimate it); pass "
            "the body length in pixels (--body-length PX)"
        )
    if traj.n_agents < 2:
        raise ValueError(f"{path.name} has {traj.n_agents} animal; the neighbour terms need at least 2")
    return traj


def _bundled_recording(n_fish: int = 8) -> Path:
    """A zebrafish recording of trajectorytools, or an error that also names ``--data``."""
    try:
        return zebrafish_path(n_fish)
    except (ModuleNotFoundError, FileNotFoundError) as error:
        raise type(error)(f"{error} (or pass --data FILE.npy)") from None


def prepare_blocks(
    traj: Trajectories, *, n_blocks: int, cutoff: float, max_gap: int,
    on_long_gap: str = "split", min_frames: int = 12,
) -> list[TrajectorySet]:
    """Cut a recording (pixels) into contiguous blocks, each preprocessed on its own.

    :func:`forcefit.splitters.contiguous_blocks`, then per block
    :func:`forcefit.preprocess.complete_pieces` (``max_gap``, ``on_long_gap``, ``min_frames``),
    the low-pass filter at ``cutoff`` Hz and body lengths. Returns one TrajectorySet per block,
    instances ``"block<k>"`` (``"block<k>/<j>"`` when split).
    """
    blocks = []
    for k, block in enumerate(contiguous_blocks(traj, n_blocks)):
        pieces = complete_pieces(block, max_gap, on_long_gap, min_frames)  # type: ignore[arg-type]
        if not len(pieces):
            raise ValueError(
                f"block {k} ({block.n_frames} frames) has no stretch of at least {min_frames} "
                "frames in which every animal is tracked; use fewer blocks (--blocks) or a "
                "longer recording"
            )
        blocks.append(to_body_lengths(lowpass(pieces, cutoff=cutoff)))
    return blocks


# -- the fish library -----------------------------------------------------------------------------
def fish_library(config: FishConfig, arena: Arena, approach: bool = True) -> ForceLibrary:
    """Inertia, repulsion, attraction, synchronisation, (centre attraction,) and the wall, at the
    first radii of the grids (the search sets them; the attraction starts at the repulsion)."""
    r, s = config.repulsion[0], config.synchronisation[0]
    terms = [Inertia(), NeighbourRepulsion(r), NeighbourAttraction(r, r + 1.0), Synchronisation(s)]
    if config.centre_attraction:
        terms.append(CentreAttraction())
    return ForceLibrary([*terms, arena.term(config.wall[0], config.wall_width, approach)])


@dataclass(frozen=True)
class Variant:
    """What a nested cross-validation fits: the target, the wall (``approach``: weighted by how
    directly the fish swims at it) and the arena's source (every fit's ``"training"`` blocks,
    or the whole ``"recording"``, as one measures a tank in the video)."""

    target: str = "heading"
    approach: bool = True
    arena_from: str = "recording"

    @property
    def label(self) -> str:
        wall = "approach" if self.approach else "inward"
        return f"{self.target} target, {wall} wall, arena from {self.arena_from}"


def fish_kernels() -> list[Kernel]:
    """The neighbour and alignment kernels of the fish (:mod:`forcefit.kernels`, hat bases)."""
    return [Kernel("neighbours", NEIGHBOUR_KNOTS), Kernel("alignment", ALIGNMENT_KNOTS)]


def fit_kernel_model(
    config: FishConfig, train: TrajectorySet, arena: Arena, wall_distance: float, approach: bool,
    n_bootstrap: int = 0,
) -> tuple[KernelFit, ForceModel]:
    """The kernels with inertia (the reference), centre attraction and the wall at
    ``wall_distance``, fitted to the heading of ``train`` (:func:`forcefit.kernels.fit_kernels`,
    cosine loss as the typed model's; smoothness by leave-one-block-out cross-validation, the
    bootstrap over blocks), and the fitted ForceModel."""
    kernels = fish_kernels()
    typed = [Inertia(), *([CentreAttraction()] if config.centre_attraction else []),
             arena.term(wall_distance, config.wall_width, approach)]
    library = kernel_library(kernels, typed)
    design = library.design(train, "heading", reference="inertia", min_speed=config.min_speed,
                            min_displacement=config.min_displacement)
    blocks = np.array([str(i).split("/")[0] for i in design.instance], dtype=object)
    fit = fit_kernels(design, kernels, smoothness=config.kernel_smoothness, loss="cosine", library=library,
                      groups=blocks, cv=len(set(blocks)), n_bootstrap=n_bootstrap, seed=0)
    model = fit.model(library, target="heading", reference="inertia", min_speed=config.min_speed,
                      min_displacement=config.min_displacement)
    return fit, model


def radius_grid(config: FishConfig) -> list[dict[str, list[float]]]:
    """The search's grid: every radius grid, the attraction's inner edge tied to repulsion."""
    grid = {GRIDS[name]: [float(v) for v in getattr(config, name)] for name in GRIDS}
    return tie_parameters(grid, {"attraction__inner": "repulsion__radius"})


def make_search(
    config: FishConfig, designs: BlockDesigns, variant: Variant, arena: Arena
) -> RadiusSearch:
    """The radius search of a variant: its target, its wall, the arena of the recording or of
    every fit's training blocks."""

    def library(train: TrajectorySet) -> ForceLibrary:
        return fish_library(config, estimate_arena(train, config.arena), variant.approach)  # type: ignore[arg-type]

    return RadiusSearch(
        designs,
        library if variant.arena_from == "training" else fish_library(config, arena, variant.approach),
        radius_grid(config),
        target=variant.target,
        groupings=config.groupings,
        min_activity=config.min_activity,
    )


def _radii(params: dict[str, Any]) -> dict[str, float]:
    return {name: params[key] for name, key in RADII.items()}


# -- configuration and result ---------------------------------------------------------------------
def _comma_separated(check: validation.Check, item: Callable[[str], Any] = str) -> Callable[[str], Any]:
    """The parse of an option of comma-separated values (``"0.5,1"``), refused unless ``check`` accepts them."""
    return validation.argument_type(check, lambda text: tuple(item(v.strip()) for v in text.split(",")))


def _grid(default: tuple[float, ...], what: str) -> Any:
    """The setting of a radius grid: comma-separated on the command line, every radius positive."""
    return setting(default, metavar="R1,R2,...", check=positive_numbers,
                   parse=_comma_separated(validation.sequence_of(validation.finite_number), float),
                   help=f"{what} radii searched, BL (default {','.join(map(str, default))})")


@dataclass(frozen=True)
class FishConfig(StudyConfig):
    """Settings of the fish study (each field's help is its option's in ``--help``; lengths in
    body lengths, BL).

    Parameters
    ----------
    data : str or Path, optional
        An idtracker.ai trajectories file; the zebrafish of trajectorytools when not given.
    body_length, fps : float, optional
        Pixels per body length and frame rate; default the file's.
    cutoff : float, optional
        Low-pass cut-off (Hz); by :func:`forcefit.preprocess.residual_cutoff` when not given.
    max_gap : float, default 0.4
        Longest tracking gap (seconds) bridged by linear interpolation.
    on_long_gap : {"split", "keep"}, default "split"
        At a longer gap, split the block there or keep the gap as missing data (``--long-gaps``).
    min_speed : float, default 0.5
        Frames slower than this (BL/s) are not fitted or scored (their heading is noise).
    min_displacement : float, default 2.0
        A fish that stays within this distance of its start in a block is not fitted there.
    min_activity : float, default 0.01
        :class:`forcefit.model.ForceModel`'s ``min_activity``.
    n_blocks : int, default 5
        Contiguous blocks of frames, held out in turn (``--blocks``; at least 3: the radii are
        chosen by cross-validation within the training blocks).
    arena : {"auto", "circle", "rectangle"}, default "auto"
        Shape of the wall (:func:`forcefit.arena.estimate_arena`).
    wall_width : float, default 0.0
        Soft edge of the wall zone; 0 is a hard edge.
    target : {"heading", "velocity"}, default "heading"
        Target of the reported model.
    wall_approach : bool, default True
        Weight the wall's push by how directly the fish swims at it; False (``--wall-inward``)
        pushes every fish near the wall inwards (:class:`forcefit.arena.CircularWall`).
    arena_from : {"recording", "training"}, default "recording"
        Estimate the arena once from the whole recording (as one measures a tank in the video),
        or for every fit from its training blocks only (:class:`Variant`).
    groupings : tuple of {"shared", "pooled"}, default ("shared", "pooled")
        Coefficient groupings chosen from with the radii: per fish, or one for all fish.
    heading_loss : {"cosine", "perpendicular"}, default "cosine"
        Loss of the reported heading fits (:class:`forcefit.model.ForceModel`); the radius
        search uses the linear fit.
    centre_attraction : bool, default True
        Include attraction to the group's centre (``--no-centre``).
    compare : bool, default True
        Also run the nested cross-validation with the other target, the other wall and the
        other arena source, each changed alone (``variants``); False in quick mode.
    second : bool, default True
        Without ``data``: also run the 15-fish recording of trajectorytools
        (:func:`forcefit.datasets.zebrafish_path`; its summary under ``recordings``); False in
        quick mode.
    horizons : tuple of float, default (0.1, 0.25, 0.5, 1.0)
        Horizons (s) of the forecasts of the held-out blocks (:mod:`forcefit.forecast`).
    turn_horizon : float, default 1.0
        Horizon (s) of the left/right turn; one of ``horizons``.
    kernel_bootstrap : int, default 20
        Bootstrap resamples (of the blocks) for the bands of the kernels fitted on all blocks
        (quick 5; 0 for none).
    kernel_smoothness : tuple of float, default (0.001, 0.01, 0.1, 1, 10)
        Smoothness penalties (second differences) of the kernels, chosen by leave-one-block-out
        cross-validation within the training blocks (:func:`forcefit.kernels.fit_kernels`).
    repulsion, attraction, synchronisation, wall : tuple of float
        Grids of the repulsion radius (= inner edge of attraction), the outer edge of
        attraction, the synchronisation radius and the wall zone.
    out, quick, n_jobs, verbose
        As in :class:`~studies._common.StudyConfig`; a fold is cheaper than a worker, so
        ``n_jobs`` changes nothing.
    """

    study: ClassVar[str] = "fish"

    data: str | Path | None = setting(
        None, metavar="FILE.npy", help="idtracker.ai trajectories file (default: the zebrafish of trajectorytools)")
    body_length: float | None = setting(None, metavar="PX", check=optional(positive_number),
                                        help="pixels per body length (default: the file's)")
    fps: float | None = setting(None, check=optional(positive_number), help="frame rate (default: the file's)")
    cutoff: float | None = setting(None, metavar="HZ", check=optional(positive_number),
                                   help="low-pass cut-off (default: by residual analysis)")
    max_gap: float = setting(0.4, metavar="S", check=non_negative_number,
                             help="longest tracking gap bridged, seconds")
    on_long_gap: str = setting("split", option="--long-gaps", choices=("split", "keep"),
                               help="split the data at longer gaps or keep them missing")
    min_speed: float = setting(0.5, metavar="BL/S", check=non_negative_number,
                               help="slower frames are not fitted or scored")
    min_displacement: float = setting(2.0, metavar="BL", check=non_negative_number,
                                      help="a fish that stays this close to its start in a block is not fitted there")
    min_activity: float = setting(0.01, check=non_negative_number,
                                  help="RMS of a design column below which its term is left out of a fit")
    n_blocks: int = setting(5, option="--blocks", check=integer_at_least(3),
                            help="held-out blocks, at least 3 (the radii are chosen within the training blocks)")
    arena: str = setting("auto", choices=("auto", "circle", "rectangle"),
                         help="shape of the arena's wall (default: the smaller enclosing shape)")
    wall_width: float = setting(0.0, metavar="BL", check=non_negative_number,
                                help="soft edge of the wall zone (default 0: hard)")
    target: str = setting("heading", choices=("heading", "velocity"), help="target of the reported model")
    wall_approach: bool = setting(True, option="--wall-inward",
                                  help="push every fish near the wall inwards, whatever its heading "
                                       "(default: weighted by how directly it swims at the wall)")
    arena_from: str = setting("recording", choices=("recording", "training"),
                              help="estimate the arena once from the whole recording, or for every fit "
                                   "from its training blocks")
    groupings: tuple[str, ...] = setting(
        GROUPINGS, metavar="G1,G2", check=items_of(GROUPINGS), parse=_comma_separated(validation.items_of(GROUPINGS)),
        help="coefficient groupings chosen from: shared (per fish), pooled (one for all) (default shared,pooled)")
    heading_loss: str = setting("cosine", choices=("cosine", "perpendicular"),
                                help="loss of the reported heading fits")
    centre_attraction: bool = setting(True, option="--no-centre", help="leave out centre attraction")
    compare: bool = setting(True, quick=False,
                            help="do not also evaluate the other target, wall and arena source")
    second: bool = setting(True, quick=False,
                           help=f"without --data, do not also run the {SECOND}-fish recording of trajectorytools")
    horizons: tuple[float, ...] = setting(
        HORIZONS, metavar="S1,S2,...", check=positive_numbers,
        parse=_comma_separated(validation.sequence_of(validation.finite_number), float),
        help=f"forecast horizons, seconds (default {','.join(map(str, HORIZONS))})")
    turn_horizon: float = setting(1.0, metavar="S", check=positive_number,
                                  help="horizon of the left/right turn, seconds (one of --horizons)")
    kernel_bootstrap: int = setting(20, quick=5, metavar="N", check=non_negative_int,
                                    help="bootstrap resamples of the blocks for the bands of the final kernels")
    kernel_smoothness: tuple[float, ...] = setting(
        KERNEL_SMOOTHNESS, metavar="S1,S2,...", check=positive_numbers,
        parse=_comma_separated(validation.sequence_of(validation.finite_number), float),
        help="smoothness penalties of the kernels, chosen by cross-validation over the training blocks "
             f"(default {','.join(map(str, KERNEL_SMOOTHNESS))})")
    repulsion: tuple[float, ...] = _grid(REPULSION_GRID, "repulsion")
    attraction: tuple[float, ...] = _grid(ATTRACTION_GRID, "attraction")
    synchronisation: tuple[float, ...] = _grid(SYNCHRONISATION_GRID, "synchronisation")
    wall: tuple[float, ...] = _grid(WALL_GRID, "wall")

    def check(self) -> None:
        if not any(abs(h - self.turn_horizon) < 1e-12 for h in self.horizons):
            raise ValueError(
                f"turn_horizon must be one of the horizons {list(self.horizons)}, got {self.turn_horizon:g}"
            )


@dataclass
class FishResult(Result):
    """What :func:`run` produced (:class:`studies._common.Result`): the tables (``folds``,
    ``per_fish``, ``coefficients``, ``selection``, ``cutoff``) and figures (``arena``,
    ``coefficients``, ``errors``, ``cutoff``) written to ``out``, and beside them the final model
    (radii chosen on all blocks, fitted to all of them) and the arena."""

    model: ForceModel | None = None
    arena: Arena | None = None


# -- figures --------------------------------------------------------------------------------------
def _colours(ids: Sequence[str]) -> dict[str, Any]:
    cmap = colormaps["tab10"]
    return {fish: cmap(k % 10) for k, fish in enumerate(ids)}


def _save(fig: Figure, path: Path) -> Path:
    fig.savefig(path, dpi=110)
    return path


def arena_figure(blocks: list[TrajectorySet], arena: Arena, wall_distance: float) -> Figure:
    """Trajectories of every fish in the arena, the wall and the wall zone shaded."""
    fig = Figure(figsize=(7, 6), layout="constrained")
    ax = plot_arena(fig.subplots(), blocks, arena, wall_distance, label="fish {}")
    ax.set(xlabel="x (BL)", ylabel="y (BL)")
    ax.set_title(f"Fish and the {arena.shape} wall (black) through the outermost positions;\n"
                 f"grey: the wall zone, within {wall_distance:g} BL of it", fontsize=10)
    ax.legend(fontsize=7, loc="best", ncols=2)
    return fig


def coefficients_figure(model: ForceModel, target: str) -> Figure:
    """The final model's coefficients per fish (bars) per term."""
    table = model.coefficients_.pivot_table(index="individual", columns="term", values="value")
    terms = [t for t in model.terms_ if not (target == "heading" and t == "inertia")]
    fig = Figure(figsize=(8, 4), layout="constrained")
    ax = fig.subplots()
    n, colours = len(table.index), _colours(list(table.index))
    width = 0.8 / max(n, 1)
    for k, fish in enumerate(table.index):
        ax.bar(np.arange(len(terms)) + (k - (n - 1) / 2) * width, table.loc[fish, terms], width,
               color=colours[fish], label="all fish" if fish == "*" else f"fish {fish}")
    ax.set_xticks(np.arange(len(terms)), terms)
    ax.set_ylabel("coefficient relative to inertia" if target == "heading" else "coefficient (BL/s)")
    kind = "one vector for all fish" if model.grouping == "pooled" else "per fish"
    ax.set_title(f"Final model: coefficients ({model.grouping}, {kind})")
    ax.legend(fontsize=7, ncols=4)
    return fig


def errors_figure(folds: pd.DataFrame, per_fish: pd.DataFrame) -> Figure:
    """Held-out directional error of model and baseline per block and per fish."""
    fig = Figure(figsize=(10, 4), layout="constrained")
    left, right = fig.subplots(1, 2)
    panels = ((left, folds, "block", "held-out block"), (right, per_fish, "fish", "fish"))
    for ax, table, key, label in panels:
        x = np.arange(len(table))
        ax.bar(x - 0.2, table["baseline"], 0.4, label="inertia only", color="0.6")
        ax.bar(x + 0.2, table["model"], 0.4, label="fish model", color="tab:blue")
        ax.set_xticks(x, table[key].astype(str))
        ax.set(xlabel=label, ylabel="directional error 1 - cos (eq. 4.9)")
    left.set_title("One-step held-out error per block")
    right.set_title("Pooled over blocks, per fish")
    left.legend(fontsize=8)
    return fig


#: colours and labels of the forecast models
MODEL_STYLE = {"inertia": ("0.5", "inertia only"), "typed": ("tab:blue", "typed terms + wall"),
               "kernel": ("tab:orange", "kernels + wall")}


def kernels_figure(recordings: Sequence[Recording]) -> Figure:
    """The fitted kernels of every recording (all blocks, bootstrap bands over blocks)."""
    names = [k.name for k in fish_kernels()]
    fig = Figure(figsize=(4.5 * len(names), 3.4 * len(recordings)))  # plot_kernels lays it out
    axes = np.atleast_2d(fig.subplots(len(recordings), len(names), squeeze=False))
    for row, r in zip(axes, recordings, strict=True):
        plot_kernels(r.kernels.table(), ax=row)
        for ax, name in zip(row, names, strict=True):
            what = "> 0 away from neighbours" if name == "neighbours" else "> 0 towards their headings"
            ax.set(title=f"{r.label}: {name} kernel ({what})", xlabel="distance (BL)")
    return fig


def horizon_figure(recordings: Sequence[Recording]) -> Figure:
    """Held-out heading-change error against the horizon, per model, one panel per recording."""
    fig = Figure(figsize=(5 * len(recordings), 4), layout="constrained")
    axes = np.atleast_1d(fig.subplots(1, len(recordings)))
    for ax, r in zip(axes, recordings, strict=True):
        for model, table in r.heading_errors.groupby("model", sort=False):
            colour, label = MODEL_STYLE.get(str(model), ("k", str(model)))
            deg = np.degrees
            ax.errorbar(table["seconds"], deg(table["error"]),
                        yerr=[deg(table["error"] - table["low"]), deg(table["high"] - table["error"])],
                        marker="o", capsize=3, color=colour, label=label)
        ax.set(xlabel="horizon (s)", ylabel="mean circular error of the heading change (deg)",
               title=f"{r.label}: focal fish rolled alone, neighbours from the data")
        ax.legend(fontsize=8)
    return fig


def turns_figure(recordings: Sequence[Recording]) -> Figure:
    """Left/right turn accuracy with its interval, per model and recording; chance dashed."""
    fig = Figure(figsize=(2.2 + 2.2 * len(recordings), 4), layout="constrained")
    ax = fig.subplots()
    names = list(dict.fromkeys(m for r in recordings for m in r.turns["model"]))
    width = 0.8 / max(len(names), 1)
    for j, name in enumerate(names):
        colour, label = MODEL_STYLE.get(name, ("k", name))
        rows = [r.turns.set_index("model").loc[name] if name in set(r.turns["model"]) else None for r in recordings]
        x = np.arange(len(recordings)) + (j - (len(names) - 1) / 2) * width
        acc = np.array([np.nan if row is None else row["accuracy"] for row in rows])
        low = np.array([np.nan if row is None else row["low"] for row in rows])
        high = np.array([np.nan if row is None else row["high"] for row in rows])
        ax.bar(x, acc, width, color=colour, label=label, yerr=[acc - low, high - acc], capsize=3)
    ax.axhline(0.5, color="k", ls="--", lw=1, label="chance")
    ax.set_xticks(np.arange(len(recordings)), [r.label for r in recordings])
    turn = recordings[0].turns["horizon"].iloc[0]
    ax.set(ylim=(0.3, 1.0), ylabel=f"left/right turn over {turn:g} s: accuracy",
           title="Held-out turn direction (95 % intervals)")
    ax.legend(fontsize=8)
    return fig


def cutoff_figure(choice: CutoffChoice, units: str) -> Figure:
    """Winter's residual analysis: residual against cut-off, the noise line, the choice."""
    fig = Figure(figsize=(6, 4), layout="constrained")
    ax = fig.subplots()
    ax.semilogy(choice.cutoffs, choice.residuals, "k.-", label="RMS residual")
    line = choice.noise_rms + choice.slope * choice.cutoffs
    ax.plot(choice.cutoffs, line, "--", color="tab:red", label="noise line")
    ax.axhline(choice.noise_rms, color="tab:red", lw=0.8)
    ax.axvline(choice.cutoff, color="tab:blue", label=f"cut-off {choice.cutoff:.2f} Hz")
    ax.set_ylim(0.3 * choice.residuals.min(), 1.5 * choice.residuals.max())
    ax.set(xlabel="cut-off (Hz)", ylabel=f"RMS residual ({units})",
           title="Residual analysis of the low-pass cut-off")
    ax.legend(fontsize=8)
    return fig


# -- the study ------------------------------------------------------------------------------------
def nested(
    search: RadiusSearch, config: FishConfig, variant: Variant, arena: Arena
) -> tuple[pd.DataFrame, pd.DataFrame, NestedCrossValidation]:
    """A variant's nested cross-validation (:func:`forcefit.search.nested_cross_validation`): one
    row per held-out block (radii, grouping, arena, rows scored, mean model and baseline errors),
    every scored row (block, instance, frame, fish, model, baseline), and the cross-validation
    itself (every fold's model and baseline)."""
    result = nested_cross_validation(search, heading_loss=config.heading_loss)
    records = []
    for fold, train, params in zip(
        result.folds.to_dict("records"), result.train, result.params, strict=True
    ):
        if variant.arena_from == "training":
            arena = estimate_arena(search.designs.data(train), config.arena)  # type: ignore[arg-type]
        records.append({
            "block": fold["block"], **_radii(params), "grouping": fold["grouping"],
            "arena": arena.shape, **{f"arena_{k}": v for k, v in arena.params.items()},
            **{k: fold[k] for k in ("n_rows", "model", "baseline")},
        })
    return pd.DataFrame(records), result.rows.rename(columns={"agent": "fish"}), result


@dataclass
class Recording:
    """What the study found on one recording (:func:`analyse`): its summary (the keys of
    ``summary.json``), tables, the final model, the arena, the blocks and the horizon forecasts
    of every model on the held-out blocks."""

    label: str
    summary: dict[str, Any]
    tables: dict[str, pd.DataFrame]
    model: ForceModel
    arena: Arena
    blocks: list[TrajectorySet]
    radii: dict[str, float]
    folds: pd.DataFrame
    per_fish: pd.DataFrame
    choice: CutoffChoice
    forecasts: dict[str, Forecast]
    heading_errors: pd.DataFrame
    turns: pd.DataFrame
    kernels: KernelFit


def _held_out(n_blocks: int, train: Sequence[int]) -> list[int]:
    return [k for k in range(n_blocks) if k not in set(train)]


def horizon_forecasts(
    config: FishConfig, designs: BlockDesigns, cv: NestedCrossValidation, variant: Variant, arena: Arena
) -> dict[str, Forecast]:
    """Every model of every fold rolled over its held-out block (:func:`forcefit.forecast.forecast_headings`):
    inertia alone (the fold's baseline), the typed model with the wall, and the kernels with the
    wall at the typed model's wall distance (both chosen and fitted without the block); the
    folds' forecasts pooled per model."""
    blocks = designs.blocks
    tables: dict[str, list[pd.DataFrame]] = {name: [] for name in MODELS}
    for train, params, model, baseline in zip(cv.train, cv.params, cv.models, cv.baselines, strict=True):
        data = designs.data(train)
        walls = estimate_arena(data, config.arena) if variant.arena_from == "training" else arena  # type: ignore[arg-type]
        _, kernels = fit_kernel_model(config, data, walls, params["wall__distance"], variant.approach)
        for held in _held_out(len(blocks), train):
            for name, fitted in (("inertia", baseline), ("typed", model), ("kernel", kernels)):
                tables[name].append(forecast_headings(fitted, blocks[held], config.horizons).table)
    return {name: Forecast(pd.concat(t, ignore_index=True), tuple(config.horizons))
            for name, t in tables.items() if t}


def _horizon_summary(errors: pd.DataFrame, turns: pd.DataFrame) -> dict[str, Any]:
    """``heading_error_at`` (model -> horizon -> mean circular error and interval, radians) and
    ``turn_accuracy`` (model -> accuracy and interval)."""
    at: dict[str, dict[str, Any]] = {}
    for row in errors.to_dict("records"):
        # the horizon in frames over the frame rate as "horizon_s": a key named "seconds" is a
        # run's timing for write_summary, which would move it out of summary.json
        entry = {k: row[k] for k in ("error", "low", "high", "n", "clusters")}
        entry["horizon_s"] = row["seconds"]
        if "improvement" in row:
            entry.update({k: row[k] for k in ("improvement", "improvement_low", "improvement_high")})
        at.setdefault(row["model"], {})[f"{row['horizon']:g}"] = entry
    turn = {row["model"]: {k: row[k] for k in ("accuracy", "low", "high", "n", "clusters", "no_turn", "left",
                                              "horizon")}
            for row in turns.to_dict("records")}
    return {"heading_error_at": at, "turn_accuracy": turn}


def analyse(config: FishConfig, path: Path, progress: Progress, label: str = "") -> Recording:
    """The study on one recording: read, preprocess, nested cross-validation, final model, and
    the horizon forecasts of every model on the held-out blocks."""
    say = f"{label}: " if label else ""
    with progress.step(f"{say}read the trajectories"):
        raw = load_recording(path, body_length=config.body_length, fps=config.fps)
        max_gap = int(round(config.max_gap * raw.fps))
        min_frames = 12
        if raw.n_frames < config.n_blocks * 3 * min_frames:
            raise ValueError(
                f"{path.name} has {raw.n_frames} frames, too few for {config.n_blocks} blocks of "
                f"at least {3 * min_frames} frames each; use fewer blocks (--blocks)"
            )
        missing = float(np.mean(~np.isfinite(raw.positions).all(axis=2)))
    with progress.step(f"{say}choose the low-pass cut-off"):
        whole = to_body_lengths(complete_pieces(raw, max_gap, config.on_long_gap, min_frames))  # type: ignore[arg-type]
        choice = residual_cutoff(whole)
        cutoff = choice.cutoff if config.cutoff is None else float(config.cutoff)
        if not 0 < cutoff < raw.fps / 2:
            raise ValueError(
                f"cutoff must be below the Nyquist frequency {raw.fps / 2:g} Hz, got {cutoff:g}"
            )

    with progress.step(f"{say}cut into {config.n_blocks} blocks and preprocess each"):
        blocks = prepare_blocks(raw, n_blocks=config.n_blocks, cutoff=cutoff, max_gap=max_gap,
                                on_long_gap=config.on_long_gap, min_frames=min_frames)

    main = Variant(config.target, config.wall_approach, config.arena_from)
    variants = [main]
    if config.compare:
        other_target = "velocity" if config.target == "heading" else "heading"
        other_arena = "recording" if config.arena_from == "training" else "training"
        variants += [Variant(other_target, main.approach, main.arena_from),
                     Variant(main.target, not main.approach, main.arena_from),
                     Variant(main.target, main.approach, other_arena)]
    with progress.step(f"{say}evaluate every neighbour term on every block"):
        designs = BlockDesigns(blocks, min_speed=config.min_speed,
                               min_displacement=config.min_displacement)
        arena = estimate_arena(blocks, config.arena)  # type: ignore[arg-type]
        searches = {v: make_search(config, designs, v, arena) for v in variants}
        terms = searches[main].candidates(range(len(blocks))).terms
        for k in range(len(blocks)):
            designs.columns(k, "velocity", terms)
    folds_of: dict[Variant, tuple[pd.DataFrame, pd.DataFrame]] = {}
    for variant in variants:
        with progress.step(f"{say}nested cross-validation: {variant.label}"):
            *folds_of[variant], cv = nested(searches[variant], config, variant, arena)
            if variant == main:
                main_cv = cv
    with progress.step(f"{say}choose the final radii on all blocks and fit"):
        every = list(range(len(blocks)))
        selection = searches[main].cross_validate(every)
        params, grouping = searches[main].best(selection)
        radii = _radii(params)
        model = searches[main].model(params, grouping, every, config.heading_loss)
    with progress.step(f"{say}fit the kernels on all blocks"):
        kernel_fit, _ = fit_kernel_model(config, designs.data(every), arena, radii["wall_distance"],
                                         main.approach, config.kernel_bootstrap)
    with progress.step(f"{say}forecast the held-out blocks over {', '.join(f'{h:g}' for h in config.horizons)} s"):
        forecasts = horizon_forecasts(config, designs, main_cv, main, arena)
        horizon_errors = heading_errors(forecasts, reference="inertia", seed=0)
        turns = turn_accuracy(forecasts, config.turn_horizon, seed=0)

    folds, rows = folds_of[main]
    # mean and standard error over the held-out blocks
    model_mean, model_se = float(folds["model"].to_numpy().mean()), float(sem(folds["model"].to_numpy()))
    base_mean, base_se = float(folds["baseline"].to_numpy().mean()), float(sem(folds["baseline"].to_numpy()))
    gain = (folds["baseline"] - folds["model"]).to_numpy()
    diff_mean, diff_se = float(gain.mean()), float(sem(gain))
    per_fish = (
        rows.groupby("fish")[["model", "baseline"]].mean().reset_index()
        .assign(n_rows=rows.groupby("fish").size().to_numpy())
    )
    per_fish["model_better"] = per_fish["model"] < per_fish["baseline"]
    folds = folds.assign(model_better=folds["model"] < folds["baseline"])
    tables: dict[str, pd.DataFrame] = {
        "cutoff": pd.DataFrame({"cutoff_hz": choice.cutoffs, "residual_bl": choice.residuals})
    }
    tables["folds"] = folds
    tables["per_fish"] = per_fish
    tables["coefficients"] = model.coefficients_
    tables["selection"] = (
        selection.rename(columns={key: name for name, key in GRIDS.items()})
        [[*GRIDS, "grouping", "directional_error"]]
        .sort_values("directional_error", ignore_index=True)
    )
    tables["horizon_errors"] = horizon_errors
    tables["turns"] = turns
    tables["kernels"] = kernel_fit.table()
    zones = kernel_fit.zones()

    grids = {name: getattr(config, name) for name in GRIDS}
    at_edge = [
        name for name, grid in grids.items()
        if params[GRIDS[name]] in (min(grid), max(grid)) and len(grid) > 1
    ]
    coef_wide = model.coefficients_.pivot_table(index="individual", columns="term", values="value")
    coef_wide = coef_wide[list(model.terms_)]
    # the zone of a term whose coefficient is 0 for every fish is not identified by the data
    zoned = ("repulsion", "attraction", "synchronisation", "wall")  # term names = radius names
    unidentified = [term for term in zoned if not (coef_wide[term] > 0).any()]

    def variant_summary(variant: Variant, f: pd.DataFrame) -> dict[str, Any]:
        error, gain = f["model"].to_numpy(), (f["baseline"] - f["model"]).to_numpy()
        return {
            **asdict(variant), "directional_error_model": float(error.mean()),
            "directional_error_model_se": float(sem(error)),
            "directional_error_baseline": float(f["baseline"].to_numpy().mean()),
            "improvement": float(gain.mean()), "improvement_se": float(sem(gain)),
            "blocks_model_better": int((f["model"] < f["baseline"]).sum()),
            "radii_per_block": f[["block", *RADII, "grouping"]].to_dict(orient="records"),
        }

    summary: dict[str, Any] = {
        # the bundled recording by name (its path is the installation's); a user's file by its path
        "data": f"trajectorytools: {path.name}" if config.data is None else str(path),
        "n_frames": raw.n_frames, "n_fish": raw.n_agents, "fps": raw.fps,
        "duration_s": raw.duration, "body_length_px": raw.body_length,
        "missing_fraction": missing, "max_gap_frames": max_gap, "on_long_gap": config.on_long_gap,
        "cutoff_hz": cutoff,
        "cutoff_method": "given" if config.cutoff is not None else "residual analysis (Winter)",
        "cutoff_residual_analysis_hz": choice.cutoff,
        "noise_rms_bl": choice.noise_rms, "noise_rms_px": choice.noise_rms * raw.body_length,
        "min_speed_bl_per_s": config.min_speed,
        "wall": "approach" if main.approach else "inward", "arena_from": main.arena_from,
        "arena": {"shape": arena.shape, **arena.params, "area_bl2": arena.area,
                  "candidate_areas_bl2": arena.areas},
        "target": config.target,
        "heading_loss": config.heading_loss if config.target == "heading" else None,
        "library": list(model.terms_),
        "baseline": "inertia only (velocity target: predicts the previous heading)",
        "n_blocks": config.n_blocks,
        "directional_error_model": model_mean, "directional_error_model_se": model_se,
        "directional_error_baseline": base_mean, "directional_error_baseline_se": base_se,
        "improvement": diff_mean, "improvement_se": diff_se,
        "relative_improvement": diff_mean / base_mean,
        "blocks_model_better": int(folds["model_better"].sum()),
        "fish_model_better": int(per_fish["model_better"].sum()),
        "n_scored_rows": len(rows),
        "baseline_error_median": float(rows["baseline"].median()),
        "model_error_median": float(rows["model"].median()),
        "baseline_error_share_of_worst_5_percent": float(
            np.sort(rows["baseline"].to_numpy())[::-1][: max(1, len(rows) // 20)].sum()
            / rows["baseline"].sum()
        ),
        "radii": radii, "radii_at_grid_edge": at_edge, "radii_of_zero_terms": unidentified,
        "radius_grids": grids, "grouping": grouping,
        "radii_per_block": folds[["block", *RADII, "grouping"]].to_dict(orient="records"),
        "coefficients": {fish: coef_wide.loc[fish].to_dict() for fish in coef_wide.index},
        "folds": folds.to_dict(orient="records"),
        "variants": [variant_summary(v, f) for v, (f, _) in folds_of.items()],
        "definitions": {
            "directional_error": (
                "1 - cos between the one-step predicted and the observed velocity (thesis eq. "
                "4.9), averaged over the moving frames of the moving fish of a held-out block "
                "(rows where model and baseline both predict); mean and standard error over blocks"
            ),
            "held_out": (
                "nested cross-validation over contiguous blocks: radii and grouping chosen by "
                "leave-one-block-out error within the training blocks, coefficients fitted on "
                "the training blocks (per fish across blocks, 'shared', or one vector, "
                "'pooled'); the baseline fitted on the same blocks with the same grouping"
            ),
            "radii": (
                "radii and grouping chosen by leave-one-block-out error on all blocks: the "
                "final model's zones (BL)"
            ),
            "heading_error_at": (
                "forcefit.forecast: the focal fish rolled forward alone from every frame of a "
                "held-out block by the fold's model (neighbours from the data); mean circular "
                "error |wrap(predicted - observed heading change)| in radians at each horizon "
                "(s), 95 % cluster-bootstrap interval (1 s clusters); improvement = inertia's "
                "error - the model's, paired; horizon_s the horizon in whole frames (s)"
            ),
            "turn_accuracy": (
                "share of rollouts whose predicted heading change over turn_horizon s has the "
                "sign (left/right) of the observed one; a model predicting no turn (inertia) "
                "scores 1/2 per rollout, so inertia's accuracy is chance, 0.5; 95 % "
                "cluster-bootstrap interval"
            ),
        },
        "kernels": {
            "knots": {"neighbours": list(NEIGHBOUR_KNOTS), "alignment": list(ALIGNMENT_KNOTS)},
            "smoothness": kernel_fit.smoothness, "smoothness_grid": list(config.kernel_smoothness),
            "typed_coefficients": kernel_fit.typed_coef,
            "zones": zones.drop(columns=["bearing"]).set_index("kernel").to_dict(orient="index"),
        },
        "horizons_s": list(config.horizons),
        "turn_horizon_s": config.turn_horizon,
        "turn_chance": 0.5,
        **_horizon_summary(horizon_errors, turns),
    }

    return Recording(label or f"{raw.n_agents} fish", summary, tables, model, arena, blocks, radii, folds,
                     per_fish, choice, forecasts, horizon_errors, turns, kernel_fit)


def run(config: FishConfig | None = None) -> FishResult:
    """Run the fish study (default ``FishConfig()``: the zebrafish into ``results/fish``) and
    write every figure and table to ``config.out``.

    Raises
    ------
    ValueError
        A setting out of range, or a file or recording the study cannot use (naming it).
    FileNotFoundError, ModuleNotFoundError
        No file at ``config.data``; without it, no trajectorytools installed.
    """
    config, out, clock = start(FishConfig, config)
    progress = Progress("fish", config.verbose)
    result = FishResult(config=config, out=out)
    path = Path(config.data) if config.data is not None else _bundled_recording()
    first = analyse(config, path, progress)
    result.model, result.arena = first.model, first.arena
    recordings = [first]
    if config.data is None and config.second:
        recordings.append(analyse(config, _bundled_recording(SECOND), progress, f"{SECOND} fish"))
    summary = first.summary
    if len(recordings) > 1:
        summary["recordings"] = {r.label: r.summary for r in recordings[1:]}
    tables, figures = result.tables, result.figures
    tables.update(first.tables)
    for r in recordings[1:]:
        tables.update({f"{_prefix(r)}{name}": table for name, table in r.tables.items()})

    with progress.step("figures and tables"):
        for name, fig in (
            ("arena", arena_figure(first.blocks, first.arena, first.radii["wall_distance"])),
            ("coefficients", coefficients_figure(first.model, config.target)),
            ("errors", errors_figure(first.folds, first.per_fish)),
            ("cutoff", cutoff_figure(first.choice, "BL")),
            ("kernels", kernels_figure(recordings)),
            ("horizon", horizon_figure(recordings)),
            ("turns", turns_figure(recordings)),
        ):
            figures[name] = _save(fig, out / f"{name}.png")
        for name, table in tables.items():
            table.to_csv(out / f"{name}.csv", index=False)

    result.seconds = clock()
    summary["seconds"] = round(result.seconds, 2)
    summary["timings_s"] = progress.timings
    summary = json_ready(summary)
    for r in recordings:
        s = r.summary
        progress.say(f"{r.label}: held-out directional error: model {s['directional_error_model']:.4f} ± "
                     f"{s['directional_error_model_se']:.4f}, inertia only {s['directional_error_baseline']:.4f} ± "
                     f"{s['directional_error_baseline_se']:.4f} (mean ± SE over {config.n_blocks} blocks; model "
                     f"better in {s['blocks_model_better']} of them)")
        turn = ", ".join(f"{m} {v['accuracy']:.3f} [{v['low']:.3f}, {v['high']:.3f}]"
                         for m, v in s["turn_accuracy"].items())
        progress.say(f"{r.label}: left/right turn over {config.turn_horizon:g} s: {turn}")
    progress.say(f"radii (BL): {first.radii}; arena: {first.arena.shape} {first.arena.params}")
    return finish(result, summary, report(summary, figures))


def _prefix(recording: Recording) -> str:
    return "fish" + recording.label.split()[0] + "_"


def report(summary: dict[str, Any], figures: dict[str, Path]) -> str:
    """``report.md``: the held-out comparison, the variants, the final model, the figures."""

    def pm(mean: float, se: float | None) -> str:
        return f"{mean:.4f} ± {se:.4f}" if se is not None else f"{mean:.4f}"

    arena = summary["arena"]
    skip = ("shape", "candidate_areas_bl2", "area_bl2")
    walls = ", ".join(f"{k} {v:.2f}" for k, v in arena.items() if k not in skip)
    lines = [
        "# Zebrafish: a fish force model against inertia alone",
        "",
        f"Data: `{Path(summary['data']).name}`: {summary['n_fish']} fish, {summary['n_frames']} "
        f"frames at {summary['fps']:g} fps, body length {summary['body_length_px']:g} px; "
        f"low-pass cut-off {summary['cutoff_hz']:.2f} Hz ({summary['cutoff_method']}); arena: "
        f"{arena['shape']} ({walls} BL).",
        "",
        f"Held-out one-step directional error (eq. 4.9), mean ± SE over {summary['n_blocks']} "
        "blocks (nested cross-validation: radii and grouping chosen without the held-out block):",
        "",
        "| model | target | wall | arena from | directional error | baseline | better in |",
        "|---|---|---|---|---|---|---|",
    ]
    for v in summary["variants"]:
        lines.append(
            f"| {'fish model' if v is summary['variants'][0] else 'variant'} | {v['target']} | "
            f"{'approach' if v['approach'] else 'inward'} | {v['arena_from']} | "
            f"{pm(v['directional_error_model'], v['directional_error_model_se'])} | "
            f"{v['directional_error_baseline']:.4f} | {v['blocks_model_better']} of "
            f"{summary['n_blocks']} blocks |"
        )
    radii = summary["radii"]
    edge, zero = summary["radii_at_grid_edge"], summary["radii_of_zero_terms"]
    coef = next(iter(summary["coefficients"].values())) if summary["grouping"] == "pooled" else None
    lines += [
        "",
        "Baseline (inertia only): "
        f"{pm(summary['directional_error_baseline'], summary['directional_error_baseline_se'])}; "
        f"improvement {pm(summary['improvement'], summary['improvement_se'])} "
        f"({100 * summary['relative_improvement']:.1f} %), better for "
        f"{summary['fish_model_better']} of {summary['n_fish']} fish.",
        "",
        f"Final model ({summary['grouping']} coefficients): repulsion within "
        f"{radii['repulsion']:g} BL, attraction in [{radii['attraction_inner']:g}, "
        f"{radii['attraction_outer']:g}) BL, synchronisation within "
        f"{radii['synchronisation']:g} BL, wall zone {radii['wall_distance']:g} BL"
        + (f"; at the edge of their grid: {edge}" if edge else "")
        + (f"; terms with zero coefficients (radius not identified): {zero}" if zero else "")
        + ".",
    ]
    if coef is not None:
        lines += ["", "Coefficients: " + ", ".join(f"{k} {v:.3f}" for k, v in coef.items()) + "."]
    recordings = {f"{summary['n_fish']} fish": summary, **summary.get("recordings", {})}
    lines += ["", "## Over a horizon", "",
              "Every fish rolled forward alone by each fold's model from every frame of its held-out "
              "block, the other fish from the data (`forcefit.forecast`). Mean circular error of the "
              "heading change (degrees, 95 % cluster-bootstrap interval), and the left/right turn over "
              f"{summary['turn_horizon_s']:g} s (accuracy; chance, and inertia, which never turns, 0.5):", ""]
    horizons = [f"{h:g}" for h in summary["horizons_s"]]
    lines += ["| recording | model | " + " | ".join(f"{h} s" for h in horizons) + " | turn accuracy |",
              "|---|---|" + "---|" * len(horizons) + "---|"]
    for label, s in recordings.items():
        for model, at in s["heading_error_at"].items():
            cells = [f"{np.degrees(at[h]['error']):.1f} [{np.degrees(at[h]['low']):.1f}, "
                     f"{np.degrees(at[h]['high']):.1f}]" for h in horizons]
            t = s["turn_accuracy"][model]
            lines.append(f"| {label} | {model} | " + " | ".join(cells)
                         + f" | {t['accuracy']:.3f} [{t['low']:.3f}, {t['high']:.3f}] (n {t['n']}) |")
    for label, s in list(recordings.items())[1:]:
        lines += ["", f"{label} (`{s['data']}`), one step ahead: model "
                  f"{pm(s['directional_error_model'], s['directional_error_model_se'])}, inertia only "
                  f"{pm(s['directional_error_baseline'], s['directional_error_baseline_se'])} "
                  f"({100 * s['relative_improvement']:.1f} %, better in {s['blocks_model_better']} of "
                  f"{s['n_blocks']} blocks)."]
    lines += ["", *(f"![{name}]({path.name})" for name, path in figures.items()), ""]
    return "\n".join(lines)


def headline_rows(summary: dict[str, Any]) -> list[tuple[str, str, str]]:
    """The combined report's row: the fish model's held-out error beside inertia alone's (the
    thesis has no fish)."""
    return [("zebrafish held-out directional error, model vs inertia only", "not in the thesis",
             f"{summary['directional_error_model']:.4f} vs {summary['directional_error_baseline']:.4f} "
             f"(better in {summary['blocks_model_better']} of {summary['n_blocks']} blocks)")]


#: the study's definition: its command line and ``python -m studies reproduce`` entry
STUDY = StudyDefinition(
    FishConfig, run, headline_rows,
    description="Fit a fish force model (neighbour terms and a custom wall term) to idtracker.ai "
                "trajectories and compare it with inertia alone on held-out blocks.",
    refused=(ValueError, FileNotFoundError, ModuleNotFoundError),
)
main = STUDY.main
reproduce = STUDY.reproduce


__all__ = ["STUDY", "FishConfig", "FishResult", "Recording", "Variant", "analyse", "fish_kernels", "fish_library",
           "fit_kernel_model", "headline_rows", "horizon_forecasts", "load_recording",
           "main", "make_search", "nested", "prepare_blocks", "radius_grid", "report", "reproduce", "run"]

if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
