"""The outputs of a spectral fit: tidy rows, verdicts, the figure and the Markdown section.

Everything here works from fit results (:class:`spectral.families.FitResult`) or from the rows
they become, so a committed ``fits.json`` renders again without any roll-out
(:func:`section_from_fits`). Each policy is an *agent*, named by its folder (:func:`agent_label`),
and every output is per agent; :func:`across_agents` counts, per env and norm, the agents each
family fits best, so that a verdict does not rest on one training run.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from .families import FAMILIES, FitResult


def agent_label(policy) -> str:
    """Name of an agent in every output: its policy folder (``spectral/policies/Ant-v5-ppo`` ->
    ``Ant-v5-ppo``; the run folder of an rl-zoo3 layout, e.g. ``Ant-v5_1``)."""
    path = Path(policy.path)
    return path.parent.name if path.suffix == ".zip" else path.name


def spectra_rows(
    spec, fits: dict[str, FitResult], with_policy: bool = True, agent: str | None = None
) -> list[dict[str, Any]]:
    """Tidy rows ``env, agent, series, norm, joint, freq_hz, psd``.

    ``series`` is "policy" or a family, ``norm`` the fit's norm (empty for the policy), ``joint``
    "mean" or a joint index. ``with_policy=False`` leaves the policy rows out (written once per
    agent). ``agent`` defaults to the env id.
    """
    agent = spec.env_id if agent is None else agent
    rows = []
    for k, f in enumerate(spec.freqs if with_policy else []):
        rows.append(
            {
                "env": spec.env_id,
                "agent": agent,
                "series": "policy",
                "norm": "",
                "joint": "mean",
                "freq_hz": f,
                "psd": spec.psd[k],
            }
        )
        for j in range(spec.psd_joint.shape[1]):
            rows.append(
                {
                    "env": spec.env_id,
                    "agent": agent,
                    "series": "policy",
                    "norm": "",
                    "joint": str(j),
                    "freq_hz": f,
                    "psd": spec.psd_joint[k, j],
                }
            )
    fpos = spec.freqs[(spec.freqs > 0) & (spec.freqs < 0.5 / spec.dt)]
    for name, fr in fits.items():
        for f, p in zip(fpos, fr.psd(fpos)):
            rows.append(
                {
                    "env": spec.env_id,
                    "agent": agent,
                    "series": name,
                    "norm": fr.norm,
                    "joint": "mean",
                    "freq_hz": f,
                    "psd": p,
                }
            )
    return rows


def fit_row(spec, fr: FitResult, band, meta: dict) -> dict[str, Any]:
    """One row of ``fits.csv``: the family's parameters, residual, spectrum settings and ``meta``
    (which names the ``agent``; the env id if it does not)."""
    return {
        "env": spec.env_id,
        "agent": meta.get("agent", spec.env_id),
        "norm": fr.norm,
        "family": fr.family,
        "sigma": fr.params["sigma"],
        "beta": fr.params.get("beta"),
        "cutoff_hz": fr.params.get("cutoff_hz"),
        "order": fr.params.get("order"),
        "residual_l2": fr.residual_l2,
        "residual_rms": fr.residual_rms,
        "n_freqs": fr.n_freqs,
        "band_lo_hz": None if band is None else band[0],
        "band_hi_hz": None if band is None else band[1],
        "dt": spec.dt,
        "nperseg": spec.nperseg,
        "episodes": len(spec.seeds),
        "skipped_episodes": len(spec.skipped_seeds),
        "mean_length": float(np.mean(spec.lengths)),
        "mean_return": float(np.mean(spec.returns)),
        "mean_length_all": float(np.mean(spec.lengths_all)),
        "mean_return_all": float(np.mean(spec.returns_all)),
        **{k: v for k, v in meta.items() if k != "agent"},
    }


def plot(
    results: list[tuple[Any, dict[str, FitResult]]],
    path: str | Path,
    band=None,
    agents: Sequence[str] | None = None,
    margin: float = 1.0,
) -> list[tuple[float, float]]:
    """Log-log figure, one panel per agent (rows) and norm (columns): policy PSD and the fitted
    spectra.

    ``results`` holds ``(spectrum, fits)`` per agent and norm; ``agents`` names the agent of each
    (default: its env id). Each panel's vertical range is the policy's, widened by ``margin``
    decades below its minimum and half a decade above the largest curve: a fit that falls far
    below the policy (a high-order low-pass beyond its cutoff, which the linear norm hardly
    penalises) leaves the panel at its lower edge instead of squashing the policy into a line.
    Returns each panel's ``(bottom, top)`` limits, row by row.
    """
    if not (np.isfinite(margin) and margin >= 0):
        raise ValueError(f"margin must be a finite number of decades >= 0, got {margin!r}")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    agents = [spec.env_id for spec, _ in results] if agents is None else list(agents)
    if len(agents) != len(results):
        raise ValueError(f"agents has {len(agents)} entries but results has {len(results)}")
    columns = list(dict.fromkeys(agents))
    norms = list(dict.fromkeys(next(iter(fits.values())).norm for _, fits in results))
    fig, axes = plt.subplots(
        len(columns), len(norms), figsize=(4.6 * len(norms), 3.6 * len(columns)), squeeze=False
    )
    styles = {
        "white": ("tab:gray", ":"),
        "colored": ("tab:pink", "--"),
        "lowpass": ("tab:blue", "-"),
    }
    unit = {"log": "dec", "linear": "rel"}
    for agent, (spec, fits) in zip(agents, results):
        norm = next(iter(fits.values())).norm
        ax = axes[columns.index(agent)][norms.index(norm)]
        inner = (spec.freqs > 0) & (
            spec.freqs < 0.5 / spec.dt * (1 - 1e-9)
        )  # the bins the fit can use
        ax.loglog(spec.freqs[inner], spec.psd[inner], color="k", lw=2.0, label="policy")
        fin = spec.freqs[inner]
        top = float(np.max(spec.psd[inner]))
        for name, fr in fits.items():
            c, ls = styles[name]
            p = fr.params
            res = f"(res {fr.residual_rms:.2f} {unit[norm]})"
            lab = {
                "white": f"white {res}",
                "colored": f"colored beta={p.get('beta', 0):.2f} {res}",
                "lowpass": f"low-pass {p.get('cutoff_hz', 0):.2f} Hz, n={p.get('order')} {res}",
            }[name]
            curve = fr.psd(fin)
            top = max(top, float(np.max(curve)))
            ax.loglog(fin, curve, color=c, ls=ls, lw=1.4, label=lab)
        ax.set_ylim(float(np.min(spec.psd[inner])) / 10.0**margin, top * 10.0**0.5)
        if band is not None:
            ax.axvspan(band[0], band[1], color="0.9", zorder=-1)
        name = (
            agent if agent.startswith(spec.env_id) else f"{spec.env_id} {agent}"
        )  # folders name their env
        ax.set_title(f"{name} ({len(spec.seeds)} episodes), {norm} norm", fontsize=9)
        ax.set_xlabel("frequency [Hz]")
        ax.set_ylabel("action PSD [unit$^2$/Hz]")
        ax.legend(fontsize=7, loc="best", framealpha=0.6)
        ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    limits = [tuple(float(v) for v in ax.get_ylim()) for row in axes for ax in row]
    plt.close(fig)
    return limits


def verdicts(rows: list[dict]) -> list[dict[str, Any]]:
    """Best family per (agent, norm) and the low-pass residual relative to the other families.

    Returns rows ``env, agent, norm, best, lowpass_vs_white, lowpass_vs_colored`` (ratios of
    residuals; below 1 means the low-pass spectrum fits better) and ``lowpass_is_white`` (its
    cutoff within 2 % of Nyquist, where the Butterworth spectrum is flat over the band: low-pass
    then says nothing beyond white noise).
    """
    out = []
    for key in dict.fromkeys((r["agent"], r["norm"]) for r in rows):
        by = {r["family"]: r for r in rows if (r["agent"], r["norm"]) == key}
        lp_row = by["lowpass"]
        nyq = 0.5 / float(lp_row["dt"])
        out.append(
            {
                "env": lp_row["env"],
                "agent": key[0],
                "norm": key[1],
                "best": min(by, key=lambda f: by[f]["residual_l2"]),
                "lowpass_vs_white": lp_row["residual_l2"] / by["white"]["residual_l2"],
                "lowpass_vs_colored": lp_row["residual_l2"] / by["colored"]["residual_l2"],
                "lowpass_is_white": bool(lp_row["cutoff_hz"] >= 0.98 * nyq),
            }
        )
    return out


def across_agents(verdict_rows: list[dict]) -> list[dict[str, Any]]:
    """Per (env, norm): how many agents each family fits best, and the range of the low-pass
    residual relative to colored noise's over the agents.

    ``verdict_rows`` are :func:`verdicts` rows. Returns rows ``env, norm, agents`` (their number),
    ``best`` (``{family: count}``, every family of :data:`FAMILIES`), ``lowpass_vs_colored_min`` and
    ``lowpass_vs_colored_max``.
    """
    out = []
    for key in dict.fromkeys((v["env"], v["norm"]) for v in verdict_rows):
        vs = [v for v in verdict_rows if (v["env"], v["norm"]) == key]
        ratios = [v["lowpass_vs_colored"] for v in vs]
        out.append(
            {
                "env": key[0],
                "norm": key[1],
                "agents": len(vs),
                "best": {f: sum(v["best"] == f for v in vs) for f in FAMILIES},
                "lowpass_vs_colored_min": min(ratios),
                "lowpass_vs_colored_max": max(ratios),
            }
        )
    return out


README_HEADING = "### Policy action spectra"
"""The first line of :func:`readme_section`'s snippet."""

README_MARKERS = (
    "<!-- spectral fit: spectral/results/fits.json as rendered by python -m spectral.fit "
    "--readme -->",
    "<!-- /spectral fit -->",
)
"""The lines between which ``--readme README.md`` puts the snippet (without its heading)."""


def readme_section(
    rows: list[dict], figure: str, meta: dict, bootstrap: list[dict] | None = None
) -> str:
    """Markdown snippet: figure link, the residual table, the verdict per norm and the policies
    used.

    ``meta`` holds the fit's ``seeds``, ``nperseg`` (as shown) and ``cli``, and the ``platform`` and
    ``date`` of its roll-outs where the fit recorded them (fits before 2026-12-20 did not: no
    sentence then). ``bootstrap`` holds one :func:`bootstrap_verdict` result per (agent, norm) with
    its ``agent`` and ``norm``; when given, the verdict table shows its intervals and shares.
    """
    algos = "/".join(sorted({str(r["algo"]).upper() for r in rows}))
    lines = [
        README_HEADING,
        "",
        f"Deterministic roll-outs of {algos} agents ({meta['seeds']} seeds per agent, Welch PSD "
        f"with nperseg={meta['nperseg']}, fs = 1/env.dt, averaged over joints and seeds). Each "
        "noise family's analytic spectrum (`lp.White/lp.Colored/lp.LowPass(...).psd(f)`) is fitted "
        "under two norms: `log`, the L2 norm of the log10 spectra over the band (`res` = that "
        "norm / sqrt(#freqs), decades RMS), and `linear`, the L2 norm of the spectra themselves "
        "(`res` = ||S_fit - S_policy|| / ||S_policy||). `sigma` follows each sampler's convention: "
        "per-step std for white and low-pass noise, the level at Nyquist (equal to white noise of "
        "that sigma) for colored noise. Reproduce with `python -m spectral.fit "
        + meta["cli"]
        + "`."
        + (
            f" Rolled out on {meta['platform']} ({meta['date']}): on another CPU or simulator "
            "version the roll-outs differ in the last digits of the physics, so a rerun there "
            "moves the numbers a little."
            if meta.get("platform")
            else ""
        ),
        "",
        f"![policy action spectra]({figure})",
        "",
        "| env | agent | norm | family | sigma | beta | cutoff [Hz] | order | res | L2 |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]

    def fmt(v, spec):
        return "" if v is None else format(v, spec)

    for r in rows:
        lines.append(
            f"| {r['env']} | {r['agent']} | {r['norm']} | {r['family']} | {r['sigma']:.3g} | "
            f"{fmt(r['beta'], '.2f')} | "
            f"{fmt(r['cutoff_hz'], '.2f')} | {fmt(r['order'], 'd')} | {r['residual_rms']:.3f} | "
            f"{r['residual_l2']:.3f} |"
        )
    vs = verdicts(rows)
    boot = {(b["agent"], b["norm"]): b for b in bootstrap or []}
    head = (
        "| env | agent | norm | best fit | low-pass / white | low-pass / colored "
        "| low-pass cutoff at Nyquist |"
    )
    rule = "|---|---|---|---|---:|---:|---|"
    if boot:
        b0 = next(iter(boot.values()))
        lines += [
            "",
            "Best family per agent and norm (residual ratios below 1: low-pass fits better; in "
            f"brackets the 95 % interval over {b0['n_boot']} bootstrap resamples of the agent's "
            "episodes, each refitted, and the share of resamples each family fits best):",
            "",
        ]
        head += " best fit in resamples (white / colored / low-pass) |"
        rule += "---|"
    else:
        lines += [
            "",
            "Best family per agent and norm (residual ratios below 1: low-pass fits better):",
            "",
        ]
    lines += [head, rule]

    def ci(value, b, key):
        return f"{value:.3f}" if b is None else f"{value:.3f} [{b[key][0]:.3f}, {b[key][1]:.3f}]"

    for v in vs:
        b = boot.get((v["agent"], v["norm"]))
        line = (
            f"| {v['env']} | {v['agent']} | {v['norm']} | {v['best']} | "
            f"{ci(v['lowpass_vs_white'], b, 'lowpass_vs_white_ci')} | "
            f"{ci(v['lowpass_vs_colored'], b, 'lowpass_vs_colored_ci')} | "
            f"{'yes (= white)' if v['lowpass_is_white'] else 'no'} |"
        )
        if boot:
            line += (
                " " + " / ".join(f"{100 * b['best_share'][f]:.0f} %" for f in FAMILIES) + " |"
                if b is not None
                else "  |"
            )
        lines.append(line)
    summary = across_agents(vs)
    if any(a["agents"] > 1 for a in summary):
        lines += [
            "",
            "Across agents (how many agents of the env each family fits best):",
            "",
            "| env | norm | agents | low-pass best | colored best | white best "
            "| low-pass / colored |",
            "|---|---|---:|---:|---:|---:|---|",
        ]
        for a in summary:
            lo, hi = a["lowpass_vs_colored_min"], a["lowpass_vs_colored_max"]
            lines.append(
                f"| {a['env']} | {a['norm']} | {a['agents']} | {a['best']['lowpass']} | "
                f"{a['best']['colored']} | {a['best']['white']} | "
                + (f"{lo:.3f}" if a["agents"] == 1 else f"{lo:.3f} to {hi:.3f}")
                + " |"
            )
    lines += [
        "",
        "Policies (all roll-outs; episodes shorter than nperseg are left out of the spectrum):",
        "",
        "| env | agent | algo | train steps | episodes used / rolled out | nperseg | mean length "
        "| mean return |",
        "|---|---|---|---|---|---|---|---|",
    ]
    seen = set()
    for r in rows:
        agent = r["agent"]
        if agent in seen:
            continue
        seen.add(agent)
        n_all = r["episodes"] + r["skipped_episodes"]
        lines.append(
            f"| {r['env']} | {agent} | {str(r['algo']).upper()} | {r['train_steps']} | "
            f"{r['episodes']} / {n_all} | {r['nperseg']} | {r['mean_length_all']:.0f} | "
            f"{r['mean_return_all']:.0f} |"
        )
    return "\n".join(lines) + "\n"


def write_readme(readme: str | Path, fits_json: str | Path) -> bool:
    """Write the snippet of ``fits_json`` (:func:`section_from_fits`) into ``readme``; True if it
    changed.

    A file with :data:`README_MARKERS` (the repository's README) gets the snippet without its
    heading between them, the rest of the file untouched; any other path is written with the whole
    snippet, unless it is an existing file that is neither marked nor an earlier snippet (it
    starts with :data:`README_HEADING`), which is never overwritten.

    Raises
    ------
    ValueError
        If ``readme`` is such an existing file, or has only one of the markers.
    """
    from .records import replace_between

    p = Path(readme)
    marked = _check_readme(p)
    snippet = section_from_fits(fits_json)
    if marked:
        return replace_between(p, README_MARKERS, snippet.split("\n", 2)[2])
    old = p.read_text() if p.is_file() else None
    p.write_text(snippet)
    return snippet != old


def _check_readme(p: Path) -> bool:
    """Whether ``p`` has both :data:`README_MARKERS`; ValueError where :func:`write_readme` would
    refuse."""
    from .records import has_markers

    if not p.is_file():
        return False
    if has_markers(p, README_MARKERS):  # raises on a lone or misplaced marker
        return True
    if not p.read_text().startswith(README_HEADING):
        raise ValueError(
            f"readme={str(p)!r} exists, has no markers {README_MARKERS[0]!r} ... "
            f"{README_MARKERS[1]!r} and is not a snippet of an earlier fit (it does not start with "
            f"{README_HEADING!r}); add the markers where the snippet goes, or pass a new file"
        )
    return False


def section_from_fits(fits_json: str | Path) -> str:
    """The README snippet of a fit, from its ``fits.json`` alone (no roll-outs): what ``--readme``
    writes, so a committed snippet can be checked against the committed results."""
    data = json.loads(Path(fits_json).read_text())
    st = data["settings"]
    return readme_section(
        data["fits"],
        st.get("figure") or "",
        {
            "seeds": st["seeds"],
            "nperseg": "/".join(str(n) for n in st["nperseg_used"]),
            "cli": st.get("cli", ""),
            "platform": st.get("platform"),
            "date": st.get("date"),
        },
        data.get("bootstrap"),
    )


def _write_csv(path: Path, rows: list[dict]) -> None:
    import csv

    keys: list[str] = []
    for r in rows:
        keys += [k for k in r if k not in keys]
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=keys)
        w.writeheader()
        w.writerows(rows)
