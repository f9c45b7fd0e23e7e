"""Tracked trajectories of herding instances: the containers, and readers and writers of files.

:class:`Trajectories` holds one herding instance: the positions of every tracked agent at every
frame, the frame rate, the agents' ids, which agent (if any) is the herder, and the length unit.
:class:`TrajectorySet` holds many instances, with agents identified across instances by id, so
that "mare 3" is the same individual in every instance (the thesis's *shared* coefficients are
fitted per individual across instances).

Files
-----
:func:`read_csv` / :func:`write_csv` (:mod:`forcefit.data.long_csv`)
    The toolkit's own long format, one row per agent per frame::

        instance,frame,id,role,x,y,fps
        1,0,S,herder,0.0,0.0,30.0
        1,0,03,follower,4.5,-1.25,30.0
        1,1,S,herder,0.02,0.0,30.0

    Ids and instance labels are strings (``"03"`` stays ``"03"``); a frame missing for an agent
    is a missing observation (NaN).
:func:`read_idtracker` (:mod:`forcefit.data.idtracker`)
    idtracker.ai's ``trajectories.npy`` (a pickled dictionary).
:func:`read_tracker` (:mod:`forcefit.data.tracker`)
    A data export of Tracker (physlets.org/tracker), the video-analysis program the thesis tracked
    its horses with.
:func:`from_arrays`, :meth:`TrajectorySet.from_arrays` (:mod:`forcefit.data.trajectories`)
    Plain numpy arrays.

A reader that meets rows without a position or frames without a row says so with a
:class:`MissingDataWarning` naming the file, and keeps the record on the data
(``TrajectorySet.reading``, :mod:`forcefit.data.reading`). An error of a reader names the file
and what it expected.

Conventions
-----------
Positions are in ``units``; the force models of :mod:`forcefit` work in body lengths (``"BL"``),
see :func:`forcefit.preprocess.to_body_lengths`. NaN marks a missing observation (an agent not
tracked at a frame); inf is always an error. Time runs from 0 at the first frame:
``times = arange(n_frames) / fps``.
"""

from forcefit.data.idtracker import read_idtracker
from forcefit.data.long_csv import CSV_COLUMNS, read_csv, write_csv
from forcefit.data.reading import READING_COLUMNS, MissingDataWarning, ReadNote
from forcefit.data.tracker import read_tracker
from forcefit.data.trajectories import Trajectories, TrajectorySet, from_arrays

__all__ = [
    "CSV_COLUMNS",
    "READING_COLUMNS",
    "MissingDataWarning",
    "ReadNote",
    "Trajectories",
    "TrajectorySet",
    "from_arrays",
    "read_csv",
    "read_idtracker",
    "read_tracker",
    "write_csv",
]
