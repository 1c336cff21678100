"""Progress bars that stay readable in log files.

On a terminal :func:`progress` is a plain ``tqdm`` bar. When the output is not a terminal (a log
file, a pipe, CI), a redrawn bar would pile up as one long line of carriage returns and cursor
movements; there the same bar prints one plain line every ``interval`` seconds (and a last line
when it closes) instead.

Used by the command-line tools in ``experiments``, ``spectral`` and ``benchmarks`` (research code:
``tqdm`` comes with the ``experiments`` extra, not with the library).
"""

from __future__ import annotations

import re
import sys

__all__ = ["progress", "LineWriter"]

_CONTROL = re.compile(r"\x1b\[[0-9;]*[A-Za-z]|\r")


class LineWriter:
    """A file wrapper for tqdm: every redraw becomes one line, control sequences are dropped."""

    def __init__(self, stream):
        self.stream = stream
        self._last = None

    def write(self, text: str) -> int:
        for part in _CONTROL.split(text):
            line = part.strip()
            if line and line != self._last:  # the closing redraw often repeats the last line
                self.stream.write(line + "\n")
                self._last = line
        return len(text)

    def flush(self) -> None:
        self.stream.flush()

    def isatty(self) -> bool:
        return False


def progress(iterable=None, *, file=None, interval: float = 30.0, **kwargs):
    """``tqdm(iterable, **kwargs)`` on a terminal; otherwise one plain line per ``interval``
    seconds.

    Parameters
    ----------
    iterable : iterable, optional
        As for ``tqdm``.
    file : text stream, optional
        Where the bar goes (default ``sys.stderr``).
    interval : float
        Seconds between lines when ``file`` is not a terminal (``mininterval`` of the bar).
    **kwargs
        Any ``tqdm`` keyword (``total``, ``desc``, ``disable``, ``unit``, ``leave``, ...).
    """
    from tqdm.auto import tqdm

    file = sys.stderr if file is None else file
    isatty = getattr(file, "isatty", None)
    if isatty is not None and isatty():
        return tqdm(iterable, file=file, **kwargs)
    kwargs["mininterval"] = max(float(kwargs.get("mininterval", 0.0)), float(interval))
    kwargs.setdefault("maxinterval", kwargs["mininterval"])
    kwargs["leave"] = True  # the last line is the summary a log reader wants
    kwargs.pop("position", None)  # nested positions move the cursor
    kwargs.setdefault("ncols", 100)
    from tqdm import tqdm as plain_tqdm  # tqdm.auto may pick the notebook widget

    return plain_tqdm(iterable, file=LineWriter(file), dynamic_ncols=False, **kwargs)
