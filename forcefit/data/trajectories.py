"""The containers of tracked trajectories: :class:`Trajectories` and :class:`TrajectorySet`.

:class:`Trajectories` holds one herding instance: the positions of every tracked agent at every
frame, the frame rate, the agents' ids, which agent (if any) is the herder, the length unit, and
a record of what reading it from a file did (:mod:`forcefit.data.reading`). :class:`TrajectorySet`
holds many instances, with agents identified across instances by id. :func:`from_arrays` builds
one instance from a numpy array (it is the constructor: arrays are not a file format), and
:meth:`TrajectorySet.to_dataframe` gives the long table, one row per agent per frame, that the
long CSV format writes.

The file formats live in the sibling modules :mod:`~forcefit.data.long_csv`,
:mod:`~forcefit.data.tracker` and :mod:`~forcefit.data.idtracker`, which import this one. The
containers' file methods (:meth:`TrajectorySet.from_csv`, :meth:`TrajectorySet.to_csv`,
:meth:`Trajectories.from_idtracker`, :meth:`Trajectories.from_tracker`) are thin delegates to
their functions: each format module registers its functions here when it is imported
(:func:`register_format_functions`; importing :mod:`forcefit.data` imports them all), so this
module imports none of them, not even inside a function, and no import runs in a circle.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator, Sequence
from typing import Any, Generic, TypeVar, overload

import numpy as np
import pandas as pd

from forcefit._typing import FloatArray, IntArray
from forcefit.data._checks import (
    PathOrBuffer,
    check_body_length,
    check_herder,
    check_ids,
    check_positions,
)
from forcefit.data.reading import ReadNote, reading_table
from forcefit.validation import positive_number

__all__ = ["LONG_COLUMNS", "Trajectories", "TrajectorySet", "from_arrays"]

#: the columns of :meth:`TrajectorySet.to_dataframe`, one row per agent per frame
LONG_COLUMNS: tuple[str, ...] = (
    "instance", "frame", "id", "role", "x", "y", "fps", "units", "body_length"
)
_FIELDS = ("positions", "fps", "ids", "herder", "instance", "units", "body_length", "reading")

# --------------------------------------------------------------------------------------------
# the file methods' functions, registered by the format modules

_FORMAT_FUNCTIONS: dict[str, Callable[..., Any]] = {}


def register_format_functions(*functions: Callable[..., Any]) -> None:
    """Make a format module's readers and writers reachable, by name, from the containers'
    file methods (see the module docstring)."""
    for function in functions:
        _FORMAT_FUNCTIONS[function.__name__] = function


def _format_function(name: str) -> Callable[..., Any]:
    return _FORMAT_FUNCTIONS[name]


# --------------------------------------------------------------------------------------------
# one instance

T = TypeVar("T")


class _Field(Generic[T]):
    """A read-only attribute of :class:`Trajectories`, stored in the slot ``_<name>``."""

    def __init__(self, doc: str) -> None:
        self.__doc__ = doc

    def __set_name__(self, owner: type, name: str) -> None:
        self._slot = f"_{name}"

    @overload
    def __get__(self, obj: None, owner: type | None = None) -> _Field[T]: ...
    @overload
    def __get__(self, obj: object, owner: type | None = None) -> T: ...
    def __get__(self, obj: object | None, owner: type | None = None) -> T | _Field[T]:
        return self if obj is None else getattr(obj, self._slot)  # type: ignore[no-any-return]


class Trajectories:
    """One herding instance: positions of every agent at every frame.

    Instances are immutable: the arrays are stored read-only and :meth:`replace` returns a
    modified copy.

    Parameters
    ----------
    positions : array-like of shape (n_frames, n_agents, 2)
        Positions in ``units``. NaN marks a missing observation; inf is an error. Copied.
    fps : float
        Frames per second, positive and finite.
    ids : sequence of n_agents labels, optional
        Unique labels of the agents, stored as strings. Default ``"0"``, ``"1"``, ...
    herder : str or int, optional
        The herder's id or index (the stallion, the dog); None when there is none.
    instance : str, default "0"
        Label of the herding instance.
    units : str, default "BL"
        Length unit of ``positions``: ``"BL"`` (body lengths), ``"px"``, ``"m"``, ...
    body_length : float, optional
        Length of one body length in ``units``; None when ``units == "BL"`` or when unknown.
    reading : iterable of ReadNote, or a reading table, optional
        What reading the instance from a file did (the readers give it; see :attr:`reading`).

    Attributes
    ----------
    positions : ndarray of shape (n_frames, n_agents, 2), read-only
    fps : float
    ids : tuple of str
    herder : int or None
        Index of the herder.
    instance : str
    units : str
    body_length : float or None
    reading : DataFrame
        What reading the instance from its file did (:mod:`forcefit.data.reading`).

    Examples
    --------
    >>> import numpy as np
    >>> t = Trajectories(np.zeros((3, 2, 2)), fps=30, ids=["S", "m1"], herder="S")
    >>> t.herder, t.herder_id, t.follower_ids
    (0, 'S', ('m1',))
    """

    __slots__ = tuple(f"_{name}" for name in _FIELDS)

    _positions: FloatArray
    _fps: float
    _ids: tuple[str, ...]
    _herder: int | None
    _instance: str
    _units: str
    _body_length: float | None
    _reading: tuple[ReadNote, ...]

    def __init__(
        self,
        positions: Any,
        fps: float,
        ids: Sequence[Any] | None = None,
        herder: str | int | None = None,
        instance: Any = "0",
        units: str = "BL",
        body_length: float | None = None,
        reading: Iterable[ReadNote] | pd.DataFrame = (),
    ) -> None:
        array = check_positions(positions)
        fps_value = positive_number(fps, "fps")
        labels = check_ids(ids, array.shape[1])
        herder_index = check_herder(herder, labels)
        if not isinstance(units, str) or not units:
            raise ValueError(
                f"units must be a non-empty string such as 'BL', 'px' or 'm', got {units!r}"
            )
        bl = check_body_length(body_length, units)
        infinite = np.isinf(array)
        if infinite.any():
            frame, agent, _ = np.argwhere(infinite)[0]
            raise ValueError(
                f"positions must not contain inf (NaN marks a missing observation); found "
                f"{int(infinite.any(axis=2).sum())} infinite positions, the first at frame "
                f"{frame}, agent {labels[agent]!r}"
            )
        if isinstance(reading, pd.DataFrame):  # a reading table, as .reading gives it
            reading = [ReadNote(**row) for row in reading.to_dict(orient="records")]
        notes = tuple(reading)
        for note in notes:
            if not isinstance(note, ReadNote):
                raise TypeError(
                    f"reading must hold ReadNote records (as the readers make them), got "
                    f"{type(note).__name__}"
                )
        array.setflags(write=False)
        set_ = object.__setattr__
        set_(self, "_positions", array)
        set_(self, "_fps", fps_value)
        set_(self, "_ids", labels)
        set_(self, "_herder", herder_index)
        set_(self, "_instance", str(instance))
        set_(self, "_units", units)
        set_(self, "_body_length", bl)
        set_(self, "_reading", notes)

    def __setattr__(self, name: str, value: Any) -> None:
        raise AttributeError(f"Trajectories is immutable; use .replace({name}=...) instead")

    def __delattr__(self, name: str) -> None:
        raise AttributeError("Trajectories is immutable")

    def _fields(self) -> dict[str, Any]:
        return {name: getattr(self, f"_{name}") for name in _FIELDS}

    def __reduce__(self) -> tuple[Any, tuple[Any, ...]]:
        # pickling and copying go through the constructor (the slots are immutable)
        return (type(self), tuple(self._fields().values()))

    # ---- alternative constructors

    @classmethod
    def from_arrays(cls, positions: Any, fps: float, **kwargs: Any) -> Trajectories:
        """Same as the constructor; see :func:`from_arrays`."""
        return cls(positions, fps, **kwargs)

    @classmethod
    def from_idtracker(cls, path_or_dict: Any, **kwargs: Any) -> Trajectories:
        """Read idtracker.ai's ``trajectories.npy``; see :func:`~forcefit.data.read_idtracker`."""
        return _format_function("read_idtracker")(path_or_dict, **kwargs)  # type: ignore[no-any-return]

    @classmethod
    def from_tracker(cls, path_or_buffer: PathOrBuffer, **kwargs: Any) -> Trajectories:
        """Read a Tracker data export; see :func:`~forcefit.data.read_tracker`."""
        return _format_function("read_tracker")(path_or_buffer, **kwargs)  # type: ignore[no-any-return]

    # ---- fields

    positions: _Field[FloatArray] = _Field(
        "Positions, ndarray of shape (n_frames, n_agents, 2), read-only."
    )
    fps: _Field[float] = _Field("Frames per second.")
    ids: _Field[tuple[str, ...]] = _Field("Agent labels, a tuple of n_agents strings.")
    herder: _Field[int | None] = _Field("Index of the herder, or None.")
    instance: _Field[str] = _Field("Label of the herding instance.")
    units: _Field[str] = _Field("Length unit of the positions.")
    body_length: _Field[float | None] = _Field("One body length in ``units``, or None.")

    @property
    def reading(self) -> pd.DataFrame:
        """What reading this instance from its file did, a tidy table (columns
        :data:`~forcefit.data.reading.READING_COLUMNS`, one row per agent and kind of gap).

        Empty for data that were complete in the file, and for data not read from a file.
        Copies (:meth:`replace`, :meth:`select`, and so every function of
        :mod:`forcefit.preprocess`) keep it: it says where the data came from.
        """
        return reading_table(self._reading)

    # ---- derived

    @property
    def n_frames(self) -> int:
        """Number of frames."""
        return int(self._positions.shape[0])

    @property
    def n_agents(self) -> int:
        """Number of agents, the herder included."""
        return int(self._positions.shape[1])

    @property
    def herder_id(self) -> str | None:
        """The herder's id, or None."""
        return None if self._herder is None else self._ids[self._herder]

    @property
    def followers(self) -> IntArray:
        """Indices of all agents but the herder, ndarray of shape (n_followers,)."""
        index = np.arange(self.n_agents, dtype=np.intp)
        return index if self._herder is None else np.delete(index, self._herder)

    @property
    def follower_ids(self) -> tuple[str, ...]:
        """Ids of all agents but the herder."""
        return tuple(i for k, i in enumerate(self._ids) if k != self._herder)

    @property
    def times(self) -> FloatArray:
        """Time of every frame in seconds from the first, ndarray of shape (n_frames,)."""
        return np.arange(self.n_frames) / self._fps

    @property
    def duration(self) -> float:
        """``(n_frames - 1) / fps`` seconds."""
        return (self.n_frames - 1) / self._fps

    def velocities(self) -> FloatArray:
        """Velocities by forward differences, in ``units`` per second.

        ``v(t) = (x(t + 1) - x(t)) * fps``; the last frame has no successor and is NaN, as is
        every velocity next to a missing position.

        Forward, not central, differences are deliberate: the force models step positions as
        ``x(t + 1) = x(t) + v(t) / fps`` and their inertia term at ``t`` is the heading of
        ``v(t - 1)``, so the velocity that a model predicts at ``t`` is exactly this one. Central
        differences mix ``v(t - 1)`` into the target at ``t``, so the inertia feature would
        predict part of its own target and its fitted coefficient would come out too large.

        Returns
        -------
        ndarray of shape (n_frames, n_agents, 2)
        """
        velocity = np.full(self._positions.shape, np.nan)
        np.subtract(self._positions[1:], self._positions[:-1], out=velocity[:-1])
        velocity[:-1] *= self._fps
        return velocity

    def speeds(self) -> FloatArray:
        """Speeds ``|v(t)|`` of :meth:`velocities`, ndarray of shape (n_frames, n_agents)."""
        velocity = self.velocities()
        return np.hypot(velocity[..., 0], velocity[..., 1])

    # ---- copies

    def replace(self, **changes: Any) -> Trajectories:
        """A copy with some fields changed (``positions``, ``fps``, ``ids``, ``herder``,
        ``instance``, ``units``, ``body_length``, ``reading``); the new fields are validated as
        in the constructor.

        When ``ids`` change and ``herder`` is not given, the herder keeps its index.
        """
        unknown = sorted(set(changes) - set(_FIELDS))
        if unknown:
            raise TypeError(
                f"replace() got unknown fields {unknown}; the fields are {list(_FIELDS)}"
            )
        return Trajectories(**{**self._fields(), **changes})

    def select(
        self, agents: Sequence[str] | None = None, frames: slice | None = None
    ) -> Trajectories:
        """Restrict to some agents and/or a slice of frames.

        Parameters
        ----------
        agents : sequence of str, optional
            Ids to keep, in the order given. The herder stays the herder if it is kept; otherwise
            the result has ``herder=None``.
        frames : slice, optional
            Frames to keep. A step ``k > 1`` keeps every k-th frame and divides ``fps`` by ``k``.

        Returns
        -------
        Trajectories
            With the same ``instance``, ``units``, ``body_length`` and ``reading``.
        """
        positions = self._positions
        ids = self._ids
        herder: int | None = self._herder
        fps = self._fps
        if agents is not None:
            if isinstance(agents, str):
                agents = [agents]
            wanted = [str(a) for a in agents]
            missing = [a for a in wanted if a not in ids]
            if missing:
                raise ValueError(f"agents {missing} are not among the ids {list(ids)}")
            if len(set(wanted)) != len(wanted):
                raise ValueError(f"agents must not repeat an id, got {wanted}")
            if not wanted:
                raise ValueError("agents must name at least one id, got an empty selection")
            index = [ids.index(a) for a in wanted]
            herder_id = self.herder_id
            positions = positions[:, index]
            ids = tuple(wanted)
            herder = ids.index(herder_id) if herder_id in ids else None
        if frames is not None:
            if not isinstance(frames, slice):
                raise TypeError(f"frames must be a slice, got {frames!r}")
            step = 1 if frames.step is None else int(frames.step)
            if step < 1:
                raise ValueError(f"frames must have a positive step, got {frames.step}")
            positions = positions[frames]
            if positions.shape[0] == 0:
                raise ValueError(
                    f"frames {frames} selects no frame of an instance with {self.n_frames} frames"
                )
            fps = fps / step
        return self.replace(positions=positions, fps=fps, ids=ids, herder=herder)

    # ---- comparison and display

    def equals(self, other: object) -> bool:
        """Exact equality of the data, NaN equal to NaN: every field but ``reading`` (which
        says how the data were read, not what they are)."""
        if not isinstance(other, Trajectories):
            return False
        return (
            self._fps == other._fps
            and self._ids == other._ids
            and self._herder == other._herder
            and self._instance == other._instance
            and self._units == other._units
            and self._body_length == other._body_length
            and self._positions.shape == other._positions.shape
            and bool(np.array_equal(self._positions, other._positions, equal_nan=True))
        )

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Trajectories):
            return NotImplemented
        return self.equals(other)

    __hash__ = None  # type: ignore[assignment]

    def __repr__(self) -> str:
        herder = "None" if self._herder is None else repr(self.herder_id)
        body = "" if self._body_length is None else f", body_length={self._body_length:g}"
        return (
            f"Trajectories(instance={self._instance!r}, n_frames={self.n_frames}, "
            f"n_agents={self.n_agents}, fps={self._fps:g}, duration={self.duration:.3g} s, "
            f"herder={herder}, units={self._units!r}{body})"
        )


def from_arrays(
    positions: Any,
    fps: float,
    ids: Sequence[Any] | None = None,
    herder: str | int | None = None,
    instance: Any = "0",
    units: str = "BL",
    body_length: float | None = None,
) -> Trajectories:
    """One instance from a positions array; the same as the :class:`Trajectories` constructor.

    Parameters
    ----------
    positions : array-like of shape (n_frames, n_agents, 2)
    fps, ids, herder, instance, units, body_length
        See :class:`Trajectories`.

    Returns
    -------
    Trajectories
    """
    return Trajectories(
        positions,
        fps,
        ids=ids,
        herder=herder,
        instance=instance,
        units=units,
        body_length=body_length,
    )


# --------------------------------------------------------------------------------------------
# many instances


def _ordered_union(groups: Iterable[Iterable[str]]) -> tuple[str, ...]:
    return tuple(dict.fromkeys(i for group in groups for i in group))


def _per_instance(value: Any, n: int, what: str, *, is_scalar: Callable[[Any], bool]) -> list[Any]:
    if is_scalar(value):
        return [value] * n
    values = list(value)
    if len(values) != n:
        raise ValueError(f"{what} must be one value or one per instance ({n}), got {len(values)}")
    return values


class TrajectorySet(Sequence[Trajectories]):
    """Many herding instances, with agents identified across instances by id.

    A :class:`collections.abc.Sequence` of :class:`Trajectories`; ``ts[k]`` is the k-th
    instance, ``ts["3"]`` the instance labelled ``"3"``, ``ts[1:3]`` a smaller set. Frame rates
    and units may differ between instances.

    Parameters
    ----------
    instances : iterable of Trajectories
        Their ``instance`` labels must be unique.
    """

    __slots__ = ("_items", "_index")

    def __init__(self, instances: Iterable[Trajectories]) -> None:
        if isinstance(instances, Trajectories):
            raise TypeError(
                "TrajectorySet takes an iterable of Trajectories; wrap a single one in a list"
            )
        items = tuple(instances)
        for k, item in enumerate(items):
            if not isinstance(item, Trajectories):
                raise TypeError(
                    f"TrajectorySet takes Trajectories, got {type(item).__name__} at position {k}"
                )
        index: dict[str, int] = {}
        for k, item in enumerate(items):
            if item.instance in index:
                raise ValueError(
                    f"instance labels must be unique, got {item.instance!r} twice "
                    f"(positions {index[item.instance]} and {k})"
                )
            index[item.instance] = k
        self._items = items
        self._index = index

    # ---- alternative constructors

    @classmethod
    def from_arrays(
        cls,
        arrays: Sequence[Any],
        fps: float | Sequence[float],
        ids: Sequence[Any] | Sequence[Sequence[Any]] | None = None,
        herder: str | int | None | Sequence[str | int | None] = None,
        instances: Sequence[Any] | None = None,
        units: str | Sequence[str] = "BL",
        body_length: float | None | Sequence[float | None] = None,
    ) -> TrajectorySet:
        """Many instances from a list of positions arrays.

        Parameters
        ----------
        arrays : sequence of array-like, each of shape (n_frames_k, n_agents_k, 2)
        fps : float or sequence of float
            One frame rate for all, or one per instance.
        ids : sequence of labels, or sequence of sequences of labels, optional
            One list of ids for every instance (all must then have the same number of agents),
            or one list per instance.
        herder : str, int, None, or a sequence of them
            The herder of every instance, or one per instance.
        instances : sequence of labels, optional
            Instance labels; default ``"0"``, ``"1"``, ...
        units : str or sequence of str
        body_length : float, None, or a sequence of them

        Returns
        -------
        TrajectorySet
        """
        arrays = list(arrays)
        n = len(arrays)

        def scalar_number(v: Any) -> bool:
            return v is None or isinstance(v, (int, float, np.number))

        fps_list = _per_instance(fps, n, "fps", is_scalar=scalar_number)
        herder_list = _per_instance(
            herder,
            n,
            "herder",
            is_scalar=lambda v: v is None or isinstance(v, (str, int, np.integer)),
        )
        units_list = _per_instance(units, n, "units", is_scalar=lambda v: isinstance(v, str))
        bl_list = _per_instance(body_length, n, "body_length", is_scalar=scalar_number)
        if ids is None:
            ids_list: list[Any] = [None] * n
        else:
            ids_seq = list(ids)
            nested = bool(ids_seq) and all(
                not isinstance(i, str) and isinstance(i, Iterable) for i in ids_seq
            )
            ids_list = _per_instance(ids_seq, n, "ids", is_scalar=lambda v: not nested)
        labels = [str(k) for k in range(n)] if instances is None else [str(i) for i in instances]
        if len(labels) != n:
            raise ValueError(f"instances must have one label per array ({n}), got {len(labels)}")
        return cls(
            Trajectories(a, f, ids=i, herder=h, instance=lab, units=u, body_length=b)
            for a, f, i, h, lab, u, b in zip(
                arrays, fps_list, ids_list, herder_list, labels, units_list, bl_list, strict=True
            )
        )

    @classmethod
    def from_csv(
        cls, path_or_buffer: PathOrBuffer, fps: float | None = None, units: str | None = None
    ) -> TrajectorySet:
        """Read the long CSV format; see :func:`~forcefit.data.read_csv`."""
        read_csv = _format_function("read_csv")
        return read_csv(path_or_buffer, fps=fps, units=units)  # type: ignore[no-any-return]

    def to_csv(self, path_or_buffer: PathOrBuffer) -> None:
        """Write the long CSV format; see :func:`~forcefit.data.write_csv`."""
        _format_function("write_csv")(self, path_or_buffer)

    # ---- sequence protocol

    def __len__(self) -> int:
        return len(self._items)

    def __iter__(self) -> Iterator[Trajectories]:
        return iter(self._items)

    @overload
    def __getitem__(self, key: int | str) -> Trajectories: ...

    @overload
    def __getitem__(self, key: slice) -> TrajectorySet: ...

    def __getitem__(self, key: int | str | slice) -> Trajectories | TrajectorySet:
        if isinstance(key, slice):
            return TrajectorySet(self._items[key])
        if isinstance(key, str):
            if key not in self._index:
                labels = list(self._index)
                shown = labels if len(labels) <= 20 else labels[:20] + ["..."]
                raise KeyError(f"no instance labelled {key!r}; the instances are {shown}")
            return self._items[self._index[key]]
        if isinstance(key, (int, np.integer)) and not isinstance(key, bool):
            return self._items[int(key)]
        raise TypeError(f"TrajectorySet indices must be int, str or slice, got {key!r}")

    def __contains__(self, item: object) -> bool:
        if isinstance(item, str):
            return item in self._index
        return any(item is t or (isinstance(item, Trajectories) and t.equals(item)) for t in self)

    # ---- summaries

    @property
    def instances(self) -> tuple[str, ...]:
        """Instance labels, in order."""
        return tuple(t.instance for t in self._items)

    @property
    def individuals(self) -> tuple[str, ...]:
        """Every id that appears in some instance, in order of first appearance."""
        return _ordered_union(t.ids for t in self._items)

    @property
    def followers(self) -> tuple[str, ...]:
        """Every id that is a follower in some instance, in order of first appearance."""
        return _ordered_union(t.follower_ids for t in self._items)

    @property
    def herders(self) -> tuple[str, ...]:
        """Every id that is the herder of some instance, in order of first appearance."""
        return _ordered_union([t.herder_id] for t in self._items if t.herder_id is not None)

    @property
    def reading(self) -> pd.DataFrame:
        """What reading the instances from their files did: the :attr:`Trajectories.reading`
        tables of all instances in one (a note shared by pieces of one instance, as
        :func:`forcefit.preprocess.fill_gaps` cuts them, appears once). Empty when the files were
        complete."""
        return reading_table(note for t in self._items for note in t._reading)

    # ---- transformations

    def map(self, func: Callable[[Trajectories], Trajectories | TrajectorySet]) -> TrajectorySet:
        """Apply ``func`` to every instance.

        ``func`` returns a :class:`Trajectories`, or a :class:`TrajectorySet` whose instances
        are all kept (as :func:`forcefit.preprocess.fill_gaps` does when it splits an instance).
        """
        out: list[Trajectories] = []
        for t in self._items:
            result = func(t)
            if isinstance(result, TrajectorySet):
                out.extend(result)
            elif isinstance(result, Trajectories):
                out.append(result)
            else:
                raise TypeError(
                    f"map(func): func must return Trajectories or TrajectorySet, got "
                    f"{type(result).__name__} for instance {t.instance!r}"
                )
        return TrajectorySet(out)

    def subset(self, instances: Iterable[Any]) -> TrajectorySet:
        """The instances with the given labels, in the order given."""
        if isinstance(instances, str):
            instances = [instances]
        labels = [str(i) for i in instances]
        missing = [lab for lab in labels if lab not in self._index]
        if missing:
            raise ValueError(f"instances {missing} are not in the set {list(self._index)}")
        return TrajectorySet(self._items[self._index[lab]] for lab in labels)

    def to_dataframe(self) -> pd.DataFrame:
        """All positions as one long table.

        Returns
        -------
        pandas.DataFrame
            Columns ``instance, frame, id, role, x, y, fps, units, body_length``, one row per
            agent per frame (missing observations included, as NaN), agent by agent.
        """
        if not self._items:
            return pd.DataFrame({c: [] for c in LONG_COLUMNS})
        return pd.concat([_long_table(t) for t in self._items], ignore_index=True)

    def equals(self, other: object) -> bool:
        """Exact equality of every instance, in order (see :meth:`Trajectories.equals`)."""
        return (
            isinstance(other, TrajectorySet)
            and len(self) == len(other)
            and all(a.equals(b) for a, b in zip(self, other, strict=True))
        )

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, TrajectorySet):
            return NotImplemented
        return self.equals(other)

    __hash__ = None  # type: ignore[assignment]

    def __repr__(self) -> str:
        shown = ", ".join(
            f"{t.instance!r} ({t.n_frames} frames, {t.n_agents} agents)" for t in self._items[:4]
        )
        more = f", ... {len(self) - 4} more" if len(self) > 4 else ""
        return (
            f"TrajectorySet({len(self)} instances: [{shown}{more}], "
            f"individuals={len(self.individuals)}, herders={list(self.herders)})"
        )


def _long_table(t: Trajectories) -> pd.DataFrame:
    """One instance as rows of :data:`LONG_COLUMNS`, agent by agent."""
    n_frames, n_agents = t.n_frames, t.n_agents
    roles = np.array(["follower"] * n_agents, dtype=object)
    if t.herder is not None:
        roles[t.herder] = "herder"
    # agent-major order, so that reading the table back meets the agents in their order
    xy = t.positions.transpose(1, 0, 2).reshape(-1, 2)
    return pd.DataFrame(
        {
            "instance": t.instance,
            "frame": np.tile(np.arange(n_frames), n_agents),
            "id": np.repeat(np.array(t.ids, dtype=object), n_frames),
            "role": np.repeat(roles, n_frames),
            "x": xy[:, 0],
            "y": xy[:, 1],
            "fps": t.fps,
            "units": t.units,
            "body_length": np.nan if t.body_length is None else t.body_length,
        }
    )
