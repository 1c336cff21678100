"""The committed policy records: each policy folder's ``<env>.json`` (written by
:mod:`spectral.train`), the zoo's published results beside them, and the README blocks made from
them (shared by :mod:`spectral.policies` and :mod:`spectral.curves`)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

ZOO_PUBLISHED = Path(__file__).resolve().parent / "zoo_published.json"


def _zoo_published() -> list[dict[str, Any]]:
    return json.loads(ZOO_PUBLISHED.read_text())["entries"]


def zoo_result(algo: str, env_id: str) -> dict[str, Any] | None:
    """The zoo's published result for ``algo`` on ``env_id``'s family (``Ant-v5`` -> ``Ant-v3``),
    from ``zoo_published.json`` (keys ``env``, ``algo``, ``mean_reward``, ``std_reward``,
    ``n_timesteps``), or None when it publishes none."""
    family = env_id.split("-v")[0]
    published = [
        z for z in _zoo_published() if z["algo"] == algo and z["env"].split("-v")[0] == family
    ]
    return published[0] if published else None


def policy_records(root: str | Path) -> list[tuple[Path, dict[str, Any]]]:
    """``(folder, record)`` for each policy folder under ``root``, in name order: a folder holding
    exactly one ``<env>.json`` with its ``<env>.zip`` beside it (other folders are skipped).

    Raises
    ------
    FileNotFoundError
        If ``root`` is not a folder.
    """
    root = Path(root)
    if not root.is_dir():
        raise FileNotFoundError(f"root={str(root)!r} is not a folder of policy folders")
    out = []
    for d in sorted(root.iterdir()):
        metas = sorted(d.glob("*.json")) if d.is_dir() else []
        metas = [m for m in metas if (d / f"{m.stem}.zip").is_file()]
        if len(metas) == 1:
            out.append((d, json.loads(metas[0].read_text())))
    return out


def best_evaluations(meta: dict[str, Any]) -> dict[int, dict[str, Any]]:
    """Training steps -> the evaluation of a record's ``evaluations`` at those steps with the most
    episodes (the first of equals), in ascending steps."""
    best: dict[int, dict[str, Any]] = {}
    for e in meta.get("evaluations", []):
        s = int(e["steps"])
        if s not in best or e["episodes"] > best[s]["episodes"]:
            best[s] = e
    return dict(sorted(best.items()))


def refilled(resume: dict[str, Any]) -> bool:
    """Whether a record's ``resumes`` entry had to refill the replay buffer (it was missing)."""
    return "refill" in str(resume.get("replay_buffer", ""))


def has_markers(path: str | Path, markers: tuple[str, str]) -> bool:
    """Whether the file ``path`` has both ``markers``, the start before the end (False: neither).

    Raises
    ------
    ValueError
        If it has only one of them, or the end only before the start.
    """
    p = Path(path)
    text = p.read_text()
    start, end = (text.find(m) for m in markers)
    if start >= 0 and text.find(markers[1], start) >= 0:
        return True
    if start >= 0 or end >= 0:
        raise ValueError(
            f"path={str(p)!r} needs both markers, {markers[0]!r} before {markers[1]!r}; found "
            + (
                "only the end"
                if start < 0
                else "the end only before the start"
                if end >= 0
                else "only the start"
            )
        )
    return False


def replace_between(path: str | Path, markers: tuple[str, str], block: str) -> bool:
    """Put ``block`` between the two ``markers`` lines of the file ``path``; True if it changed.

    Raises
    ------
    ValueError
        If the file lacks either marker, or has the end only before the start.
    """
    p = Path(path)
    start, end = markers
    if not has_markers(p, markers):
        raise ValueError(f"path={str(p)!r} has no markers {start!r} ... {end!r}")
    text = p.read_text()
    head, rest = text.split(start, 1)
    _, tail = rest.split(end, 1)
    new = f"{head}{start}\n{block}{end}{tail}"
    if new != text:
        p.write_text(new)
    return new != text
