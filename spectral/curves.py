r"""Learning curves of the trained policies, from the evaluations their records keep.

Each policy folder's ``<env>.json`` (written by :mod:`spectral.train`) lists its deterministic
evaluations under ``evaluations``: the training steps of the evaluated model, the episodes, the mean
and standard deviation of the return. :func:`learning_curves` reads them into one curve per run;
:func:`history_table` prints them as Markdown (the README's "evaluation history") and
:func:`plot_learning_curves` draws one panel per run with the zoo's published return beside it and
the resumes whose replay buffer had to be refilled marked. Command line::

    python -m spectral.policies curves spectral/policies --figure docs/figures/policies.png \
        --readme README.md

Snapshots (records marked ``not_trained_further``) are left out: they are an earlier checkpoint of
a run whose own record holds their evaluation.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from .records import best_evaluations, policy_records, refilled, replace_between, zoo_result

HISTORY_MARKERS = (
    "<!-- evaluation history: python -m spectral.policies curves spectral/policies "
    "--readme README.md -->",
    "<!-- /evaluation history -->",
)


def learning_curves(root: str | Path) -> list[dict[str, Any]]:
    """One learning curve per policy run under ``root``.

    Parameters
    ----------
    root : str or Path
        Folder of policy folders (each with ``<env>.zip`` and ``<env>.json``), such as
        ``spectral/policies``.

    Returns
    -------
    list of dict
        In folder order, one per run not marked ``not_trained_further``: ``policy`` (folder name),
        ``algo``, ``env_id``, ``steps`` and ``steps_requested`` (the record's), ``points`` (one per
        evaluated step count, ascending: ``steps``, ``return_mean``, ``return_std``, ``episodes``,
        ``length_mean`` (None where not recorded), the evaluation of that step count with the most
        episodes), ``refills`` (training steps at
        which a resume refilled the replay buffer) and ``zoo`` (the zoo's published result for the
        same algorithm and env family, or None).

    Raises
    ------
    FileNotFoundError
        If ``root`` is not a folder.
    """
    curves = []
    for folder, meta in policy_records(root):
        if meta.get("not_trained_further"):
            continue
        points = [
            {
                "steps": s,
                "return_mean": float(e["return_mean"]),
                "return_std": float(e["return_std"]),
                "episodes": int(e["episodes"]),
                "length_mean": None if e.get("length_mean") is None else float(e["length_mean"]),
            }
            for s, e in best_evaluations(meta).items()
        ]
        refills = [
            int(r["at_steps"]) for r in meta.get("resumes", []) if refilled(r) and "at_steps" in r
        ]
        curves.append(
            {
                "policy": folder.name,
                "algo": meta["algo"],
                "env_id": meta["env_id"],
                "steps": int(meta["steps"]),
                "steps_requested": int(meta["steps_requested"]),
                "points": points,
                "refills": refills,
                "zoo": zoo_result(meta["algo"], meta["env_id"]),
            }
        )
    return curves


def _steps(n: int) -> str:
    """``2,000,000 -> '2M'``, ``1,001,472 -> '1.00M'``, ``3,572,123 -> '3.57M'``,
    ``623,887 -> '624k'``."""
    if n >= 1_000_000:
        return f"{n // 1_000_000}M" if n % 1_000_000 == 0 else f"{n / 1e6:.2f}M"
    if n >= 1000:
        return f"{n / 1e3:.0f}k"
    return str(n)


def history_table(root: str | Path) -> str:
    """:func:`learning_curves` as a Markdown table: per run, every evaluated step count with its
    return (mean +- std; the episodes and their mean length in brackets), then the zoo's published
    return.

    Parameters
    ----------
    root : str or Path
        Folder of policy folders.

    Returns
    -------
    str
        The table, ending in a newline.
    """
    lines = [
        "| policy | deterministic return at training steps: return +- std "
        "(episodes, mean length) | zoo's published return |",
        "|---|---|---|",
    ]
    for c in learning_curves(root):
        pts = (
            "; ".join(
                f"{_steps(p['steps'])}: {p['return_mean']:.0f} +- {p['return_std']:.0f} "
                f"({p['episodes']}"
                + ("" if p["length_mean"] is None else f", {p['length_mean']:.0f} steps")
                + ")"
                for p in c["points"]
            )
            or "not evaluated"
        )
        if c["refills"]:
            pts += " (replay buffer refilled at " + ", ".join(_steps(s) for s in c["refills"]) + ")"
        z = c["zoo"]
        zz = (
            "none published"
            if z is None
            else f"{z['mean_reward']:.0f} +- {z['std_reward']:.0f} at "
            f"{_steps(int(z['n_timesteps']))} ({z['env']})"
        )
        lines.append(f"| `{c['policy']}` ({c['algo'].upper()}) | {pts} | {zz} |")
    return "\n".join(lines) + "\n"


def plot_learning_curves(curves: list[dict[str, Any]], path: str | Path) -> None:
    """One panel per run: its deterministic return (+- std) against training steps, up to the zoo's
    step budget, beside the zoo's published return (dashed, its std shaded) and with the resumes
    that refilled the replay buffer marked (dotted).

    Parameters
    ----------
    curves : list of dict
        What :func:`learning_curves` returns.
    path : str or Path
        The image to write (PNG); its folder is created.

    Raises
    ------
    ValueError
        If ``curves`` is empty.
    """
    if not curves:
        raise ValueError(
            "curves is empty: no policy run to plot (is the root a folder of policy folders?)"
        )
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cols = 2 if len(curves) > 1 else 1
    rows = -(-len(curves) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(5.2 * cols, 3.3 * rows), squeeze=False)
    for ax, c in zip(axes.flat, curves):
        x = [p["steps"] / 1e6 for p in c["points"]]
        y = [p["return_mean"] for p in c["points"]]
        err = [p["return_std"] for p in c["points"]]
        ax.errorbar(
            x, y, yerr=err, marker="o", ms=4, capsize=3, color="tab:blue", label="this run (+- std)"
        )
        z = c["zoo"]
        if z is not None:
            ax.axhline(
                z["mean_reward"],
                color="k",
                ls="--",
                lw=1.2,
                label=f"zoo, {z['env']} at {_steps(int(z['n_timesteps']))} steps",
            )
            ax.axhspan(
                z["mean_reward"] - z["std_reward"],
                z["mean_reward"] + z["std_reward"],
                color="0.85",
                zorder=-2,
            )
        for i, s in enumerate(c["refills"]):
            ax.axvline(
                s / 1e6,
                color="tab:red",
                ls=":",
                lw=1.2,
                label="replay buffer refilled" if i == 0 else None,
            )
        ax.set_xlim(0, c["steps_requested"] / 1e6 * 1.02)
        lows = [m - e for m, e in zip(y, err)]
        ax.set_ylim(
            bottom=min([0.0, *lows]) * 1.05
        )  # from zero: the gap to the zoo at its true scale
        ax.set_title(
            f"{c['policy']} ({c['algo'].upper()}): {c['steps']:,} of {c['steps_requested']:,} steps"
            + ("" if z is not None else "; the zoo publishes none"),
            fontsize=9,
        )
        ax.set_xlabel("training steps [millions]")
        ax.set_ylabel("deterministic return")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7, loc="best", framealpha=0.6)
    for ax in list(axes.flat)[len(curves) :]:
        ax.set_visible(False)
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def update_readme(readme: str | Path, root: str | Path) -> bool:
    """Replace the evaluation history between :data:`HISTORY_MARKERS` in ``readme``; True if it
    changed.

    Raises
    ------
    ValueError
        If ``readme`` lacks either marker.
    """
    return replace_between(readme, HISTORY_MARKERS, history_table(root))
