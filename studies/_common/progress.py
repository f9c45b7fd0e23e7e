"""Where a study's progress goes: one reporter, a step timer, and log lines.

By default every message is a line on stderr (or the stream a :class:`Progress` names);
``python -m studies reproduce`` installs progress bars with :func:`reporting`, and the same
messages then scroll above the bars.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from contextvars import ContextVar


class Reporter:
    """Where a study's progress goes; this base class prints each message as a line on stderr.

    ``stage(name, total)`` announces a sweep of ``total`` cells (``None``: a sequence of steps of
    unknown length) and ``advance()`` counts one finished cell or step.
    """

    def message(self, text: str) -> None:
        print(text, file=sys.stderr, flush=True)

    def stage(self, name: str, total: int | None) -> None:
        """A new stage of the running study."""

    def advance(self, n: int = 1) -> None:
        """``n`` more cells or steps of the current stage are done."""


_REPORTER: ContextVar[Reporter | None] = ContextVar("studies_reporter", default=None)


@contextmanager
def reporting(reporter: Reporter) -> Iterator[Reporter]:
    """Send the progress of every study run inside the block to ``reporter``."""
    token = _REPORTER.set(reporter)
    try:
        yield reporter
    finally:
        _REPORTER.reset(token)


def reporter() -> Reporter | None:
    """The reporter installed by :func:`reporting`, or ``None``."""
    return _REPORTER.get()


class Progress:
    """Print every step of a study with its duration, and keep the timings.

    ``stream`` is ``"stdout"`` or ``"stderr"``, looked up when printing (so captured output
    works). A step that raises is reported as failed, and the error goes on.
    """

    def __init__(self, name: str, verbose: bool = True, stream: str = "stdout") -> None:
        if stream not in ("stdout", "stderr"):
            raise ValueError(f"stream must be 'stdout' or 'stderr', got {stream!r}")
        self.name = name
        self.verbose = verbose
        self.stream = stream
        self.timings: dict[str, float] = {}

    def _print(self, text: str, end: str = "\n") -> None:
        print(text, end=end, file=getattr(sys, self.stream), flush=True)

    def say(self, message: str) -> None:
        if self.verbose:
            sink = reporter()
            if sink is None:
                self._print(f"[{self.name}] {message}")
            else:
                sink.message(f"[{self.name}] {message}")

    @contextmanager
    def step(self, name: str) -> Iterator[None]:
        sink = reporter() if self.verbose else None
        if sink is not None:
            sink.stage(name, None)
        elif self.verbose:
            self._print(f"[{self.name}] {name} ...", end="")
        start = time.perf_counter()
        try:
            yield
        except BaseException:
            if sink is not None:
                sink.message(f"[{self.name}] {name} ... failed")
            elif self.verbose:
                self._print(" failed")
            raise
        seconds = time.perf_counter() - start
        self.timings[name] = round(seconds, 3)
        if sink is not None:
            sink.message(f"[{self.name}] {name} ... {seconds:.2f} s")
            sink.advance()
        elif self.verbose:
            self._print(f" {seconds:.2f} s")


def log(study: str, verbose: bool, message: str) -> None:
    """Report ``[study] message`` (a line on stderr without a reporter) when ``verbose``."""
    if verbose:
        (reporter() or Reporter()).message(f"[{study}] {message}")
