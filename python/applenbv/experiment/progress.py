"""A plain-text progress bar with an ETA (stderr; no dependency).

On a terminal the bar is redrawn in place (``\\r``); otherwise (a log file, CI) one line is
printed per finished item, so the log shows the same information without control characters.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import TextIO

__all__ = ["Progress", "format_duration"]


def format_duration(seconds: float) -> str:
    """``"1h02m"``, ``"3m07s"`` or ``"42s"`` (``"?"`` for a negative or non-finite value)."""
    if not seconds >= 0.0 or seconds == float("inf"):
        return "?"
    total = round(seconds)
    hours, rest = divmod(total, 3600)
    minutes, secs = divmod(rest, 60)
    if hours:
        return f"{hours}h{minutes:02d}m"
    if minutes:
        return f"{minutes}m{secs:02d}s"
    return f"{secs}s"


class Progress:
    """Counts finished items and prints ``[####....] done/total elapsed ETA failed last``.

    Parameters
    ----------
    total : int
        Items expected.
    stream : text stream
        Where to print (usually ``sys.stderr``).
    unit : str
        What the items are called ("runs", "controls").
    width : int
        Characters of the bar.
    clock : callable, optional
        Time source in seconds (default :func:`time.monotonic`; injectable for tests).
    """

    def __init__(
        self,
        total: int,
        stream: TextIO,
        *,
        unit: str = "items",
        width: int = 24,
        clock: Callable[[], float] | None = None,
    ) -> None:
        self.total = max(0, int(total))
        self.stream = stream
        self.unit = unit
        self.width = width
        self._clock: Callable[[], float] = clock if clock is not None else time.monotonic
        self.start = float(self._clock())
        self.done = 0
        self.failed = 0
        isatty = getattr(stream, "isatty", None)
        self.interactive = bool(isatty()) if callable(isatty) else False

    def eta_seconds(self) -> float | None:
        """Remaining time at the mean rate so far (``None`` before the first item)."""
        if self.done == 0:
            return None
        elapsed = float(self._clock()) - self.start
        return elapsed / self.done * (self.total - self.done)

    def line(self, last: str = "") -> str:
        """The current progress line."""
        fraction = self.done / self.total if self.total else 1.0
        filled = round(fraction * self.width)
        bar = "#" * filled + "." * (self.width - filled)
        elapsed = float(self._clock()) - self.start
        eta = self.eta_seconds()
        text = (
            f"[{bar}] {self.done}/{self.total} {self.unit} ({100.0 * fraction:.0f}%) "
            f"elapsed {format_duration(elapsed)} ETA "
            f"{'?' if eta is None else format_duration(eta)} failed {self.failed}"
        )
        return f"{text} | {last}" if last else text

    def step(self, last: str = "", *, failed: bool = False) -> None:
        """Count one finished item and print the line."""
        self.done += 1
        self.failed += int(failed)
        self.show(last + (" FAILED" if failed else ""))

    def show(self, last: str) -> None:
        """Print the line with ``last`` as its note, counting nothing (something else finished,
        e.g. a control of the sweep between two runs)."""
        text = self.line(last)
        if self.interactive:
            self.stream.write("\r" + text[:160].ljust(160))
        else:
            self.stream.write(text + "\n")
        self.stream.flush()

    def close(self) -> None:
        """End the line of an interactive bar."""
        if self.interactive and self.done:
            self.stream.write("\n")
            self.stream.flush()
