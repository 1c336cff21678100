"""Render a study's results folder (or a folder of them) into figures and Markdown.

Which study wrote a folder is read from its ``config.json``; the rendering is that study's
(:meth:`experiments.studies.base.Study.render`): heatmaps for ``gym``, the smoothness table and
controls figure, the overhead table, the racing box plot, the arm table.
"""

from __future__ import annotations

import json
import os
import sys

from experiments.render import improvement_pct, markdown_table, pooled_returns, reward_grid
from experiments.studies import get_study
from experiments.studies.base import UnfinishedRun

__all__ = ["render_report", "improvement_pct", "reward_grid", "markdown_table", "pooled_returns"]


def _study_dirs(results_dir: str) -> list[str]:
    if os.path.exists(os.path.join(results_dir, "config.json")):
        return [results_dir]
    subs = sorted(os.path.join(results_dir, d) for d in os.listdir(results_dir)
                  if os.path.exists(os.path.join(results_dir, d, "config.json")))
    if not subs:
        raise ValueError(f"{results_dir} is neither a study results folder (config.json) nor a folder of them")
    return subs


def render_report(results_dir: str, out: str | None = None) -> list[str]:
    """Render every study under ``results_dir`` into ``out`` (default ``<results_dir>/report``).

    Parameters
    ----------
    results_dir : str
        A results folder (with ``config.json``) or a folder of them.
    out : str, optional
        Report folder; also gets a ``README.md`` linking every file.

    Returns
    -------
    list of str
        The written files.
    """
    if not os.path.isdir(results_dir):
        raise ValueError(f"results folder {results_dir!r} does not exist")
    dirs = _study_dirs(results_dir)
    out = out or os.path.join(results_dir, "report")
    os.makedirs(out, exist_ok=True)
    files = []
    for d in dirs:
        with open(os.path.join(d, "config.json")) as f:
            name = json.load(f)["study"]
        try:
            study = get_study(name)
        except ValueError as err:
            raise ValueError(f"{d}: {err}") from None
        label = os.path.basename(os.path.normpath(d)) if len(dirs) > 1 else name
        try:
            files += study.render(d, label, out)
        except UnfinishedRun as err:
            if len(dirs) == 1:
                raise
            print(f"skipped: {err}", file=sys.stderr)  # a long run between slices
    with open(os.path.join(out, "README.md"), "w") as f:
        f.write("# Report\n\n" + "".join(f"- [{os.path.basename(p)}]({os.path.basename(p)})\n" for p in files))
    return files
