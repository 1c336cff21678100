"""Optional progress bars for the library's long loops (episodes, model fitting).

``tqdm`` is not a dependency of the library: it comes with the ``gym`` and ``experiments``
extras. Without it, :func:`progress` says so once and the loop runs without a bar.
"""

from __future__ import annotations

import sys
import warnings

__all__ = ["progress"]


def progress(**kwargs):
    """A ``tqdm`` bar (``tqdm.auto.tqdm(**kwargs)``), or None when tqdm is not installed.

    On a terminal the bar redraws; elsewhere (a log file, CI) it prints one line every 30 s.
    """
    try:
        from tqdm.auto import tqdm
    except ImportError:
        warnings.warn(
            "progress=True needs tqdm (pip install tqdm); running without a bar", stacklevel=3
        )
        return None
    if not sys.stderr.isatty():
        kwargs.setdefault("mininterval", 30.0)
    return tqdm(**kwargs)
