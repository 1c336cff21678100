"""Fit white, colored and low-pass noise spectra to policy action spectra: roll-outs, fits, outputs.

The fits are :mod:`spectral.families` (the norms, the closed-form levels and the searches, the
bootstrap over episodes); the rows, verdicts, figure and Markdown section are
:mod:`spectral.report`. This module ties them to the policies: it rolls each agent out
(:func:`spectral.psd.policy_spectrum`), fits it under every norm and writes every output
(:func:`run`, the CLI). The names of both modules are importable from here as well.

Several agents of one env (other algorithms, seeds) are fitted side by side, so that a verdict
does not rest on one training run: each policy is an *agent*, named by its folder, and every
output is per agent.

CLI::

    python -m spectral.fit --env Ant-v5 Humanoid-v5 --seeds 100 --out spectral/results \
        --figure docs/figures/spectral.png --readme section.md
    python -m spectral.fit --policy spectral/policies/Ant-v5 spectral/policies/Ant-v5-ppo ...
    python docs/generate.py    # the documentation's spectral page from the new fits.json

writes ``spectra.csv`` (tidy: env, agent, series, norm, joint, freq_hz, psd), ``fits.csv`` /
``fits.json`` (parameters and residuals per agent and family), the figure and, with ``--readme
FILE``, the Markdown section (:func:`spectral.report.write_readme`; the documentation's spectral
page is generated from ``fits.json`` by ``docs/generate.py``).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from .families import (
    FAMILIES,
    NORMS,
    FitResult,
    UnitSpectra,
    _check_norm,
    band_mask,
    bootstrap_verdict,
    fit_all,
    fit_colored,
    fit_lowpass,
    fit_white,
)
from .policies import ALGOS
from .report import (
    README_HEADING,
    README_MARKERS,
    _check_readme,
    _write_csv,
    across_agents,
    agent_label,
    fit_row,
    plot,
    readme_section,
    section_from_fits,
    spectra_rows,
    verdicts,
    write_readme,
)

__all__ = [
    "FAMILIES",
    "NORMS",
    "FitResult",
    "UnitSpectra",
    "band_mask",
    "bootstrap_verdict",
    "fit_all",
    "fit_colored",
    "fit_lowpass",
    "fit_white",
    "README_HEADING",
    "README_MARKERS",
    "across_agents",
    "agent_label",
    "fit_row",
    "plot",
    "readme_section",
    "section_from_fits",
    "spectra_rows",
    "verdicts",
    "write_readme",
    "run",
    "main",
]


def run(
    envs: Sequence[str | None] | None,
    policies: Sequence[str | None] | None = None,
    seeds: int = 100,
    max_steps: int | None = None,
    nperseg: int | str | Sequence[int | str] = "auto",
    band: Sequence[float] | None = None,
    orders: Sequence[int] = range(1, 11),
    out: str | Path = "spectral/results",
    figure: str | Path | None = "docs/figures/spectral.png",
    readme: str | Path | None = None,
    progress: bool = True,
    cli: str = "",
    norms: Sequence[str] = NORMS,
    algo: str | None = None,
    bootstrap: int = 100,
    bootstrap_seed: int = 0,
) -> list[dict[str, Any]]:
    """Roll out, fit under every norm in ``norms`` and write all outputs; returns the fit rows.

    Each entry of ``policies`` is one agent, fitted in ``envs``' entry of the same index: an env id,
    or None for the env the policy was trained in (its ``<env>.json``, else the zip's name); an env
    may have several agents. ``policies=None`` takes the packaged policy of each env. Agents are
    named by :func:`agent_label`; two of one name are an error.

    ``algo`` picks the run when a policy is an rl-zoo3 log root (default: inferred per policy).

    ``nperseg`` is one Welch segment length for all agents or one per agent; "auto" picks the
    largest power of two <= 256 that 75% of the episodes reach (episodes shorter than ``nperseg``
    are skipped).

    ``bootstrap`` resamples of each agent's episodes are refitted per norm
    (:func:`bootstrap_verdict`, seeded by ``bootstrap_seed``) for the verdicts' uncertainty; 0
    skips it (also for an agent with a single usable episode).
    """
    import torch

    from .policies import load_policy, packaged_policy_path
    from .psd import policy_spectrum

    torch.set_num_threads(1)
    if not envs and not policies:
        raise ValueError(
            "envs and policies are both empty: pass the env ids, the policies, or both"
        )
    if policies is None:
        policies = [None] * len(envs)
    if not envs:
        envs = [None] * len(policies)
    if len(policies) != len(envs):
        raise ValueError(f"policies has {len(policies)} entries but envs has {len(envs)}")
    if any(e is None and p is None for e, p in zip(envs, policies)):
        raise ValueError("an entry with neither env nor policy: pass the env id or the policy")
    if seeds < 1:
        raise ValueError(f"seeds={seeds} must be >= 1")
    if int(bootstrap) != bootstrap or bootstrap < 0:
        raise ValueError(f"bootstrap={bootstrap!r} must be an integer >= 0 (0: no bootstrap)")
    norms = [_check_norm(n) for n in dict.fromkeys(norms)]
    if not norms:
        raise ValueError("norms is empty; allowed: " + ", ".join(NORMS))
    npers = [nperseg] if isinstance(nperseg, (str, int, np.integer)) else list(nperseg)
    npers = [n if n == "auto" else int(n) for n in npers]
    if len(npers) == 1:
        npers = npers * len(envs)
    if len(npers) != len(envs):
        raise ValueError(f"nperseg has {len(npers)} entries but there are {len(envs)} agents")
    if readme is not None:
        _check_readme(Path(readme))  # before the roll-outs, not after them
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    results, rows, spec_rows, agents = [], [], [], []  # agents: the agent of each entry of results
    boots = []  # one bootstrap_verdict per (agent, norm)
    pols, labels = [], []
    for env, path in zip(envs, policies):  # load all first: a bad policy fails before any roll-out
        pol = load_policy(
            packaged_policy_path(env) if path is None else path, algo=algo, env_id=env
        )
        name = agent_label(pol)
        if name in labels:
            raise ValueError(
                f"policies: two agents named {name!r} (the policy folder's name); "
                "each agent needs a folder of its own"
            )
        pols.append(pol)
        labels.append(name)
    for i, (pol, agent) in enumerate(zip(pols, labels)):
        env = pol.env_id
        print(f"[fit] {env} {agent}: {pol.describe()}", flush=True)
        t0 = time.time()
        spec = policy_spectrum(
            pol, env, seeds=seeds, max_steps=max_steps, nperseg=npers[i], progress=progress
        )
        t_roll = time.time() - t0
        for j, norm in enumerate(norms):
            t0 = time.time()
            fits = fit_all(spec.freqs, spec.psd, spec.dt, band=band, orders=orders, norm=norm)
            t_fit = time.time() - t0
            meta = {
                "agent": agent,
                "policy": str(pol.path),
                "algo": pol.algo,
                "train_steps": pol.meta.get("steps"),
                "train_seed": pol.meta.get("seed"),
                "vecnormalize": str(pol.vecnormalize_path) if pol.vecnormalize_path else None,
                "rollout_s": round(t_roll, 1),
                "fit_s": round(t_fit, 2),
            }
            for fr in fits.values():
                rows.append(fit_row(spec, fr, band, meta))
            spec_rows += spectra_rows(spec, fits, with_policy=j == 0, agent=agent)
            results.append((spec, fits))
            agents.append(agent)
            if bootstrap and len(spec.seeds) >= 2:
                t0 = time.time()
                b = bootstrap_verdict(
                    spec,
                    norm,
                    n_boot=bootstrap,
                    seed=bootstrap_seed,
                    band=band,
                    orders=orders,
                    progress=progress,
                )
                boots.append(
                    {
                        "env": env,
                        "agent": agent,
                        "norm": norm,
                        **b,
                        "bootstrap_s": round(time.time() - t0, 1),
                    }
                )
            if progress:
                print(
                    f"[fit] {env} {agent} ({norm} norm): "
                    + ", ".join(f"{k} res={v.residual_rms:.3f}" for k, v in fits.items())
                    + f" (rollout {t_roll:.0f}s, fit {t_fit:.1f}s)",
                    flush=True,
                )
    _write_csv(out / "spectra.csv", spec_rows)
    _write_csv(out / "fits.csv", rows)
    nperseg_used = {agent: spec.nperseg for agent, (spec, _) in zip(agents, results)}
    per_order: dict[str, dict] = {}
    for agent, (spec, fits) in zip(agents, results):
        per_order.setdefault(agent, {})[fits["lowpass"].norm] = {
            str(o): {"cutoff_hz": c, "residual_l2": r}
            for o, (c, r) in fits["lowpass"].per_order.items()
        }
    vs = verdicts(rows)
    from experiments.platform import platform_key  # the roll-outs' last digits depend on it

    with open(out / "fits.json", "w") as f:
        json.dump(
            {
                "fits": rows,
                "verdicts": vs,
                "across_agents": across_agents(vs),
                "lowpass_per_order": per_order,
                "bootstrap": boots,
                "settings": {
                    "seeds": seeds,
                    "max_steps": max_steps,
                    "nperseg": npers,
                    "bootstrap": bootstrap,
                    "bootstrap_seed": bootstrap_seed,
                    "nperseg_used": list(nperseg_used.values()),
                    "band": band,
                    "orders": list(orders),
                    "norms": norms,
                    "figure": None if figure is None else str(figure),
                    "cli": cli,
                    "platform": platform_key(),
                    "date": time.strftime("%Y-%m-%d"),
                },
            },
            f,
            indent=2,
        )
    if figure is not None:
        plot(results, figure, band=band, agents=agents)
    if readme is not None:
        write_readme(readme, out / "fits.json")
    return rows


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m spectral.fit",
        description="Fit noise families to policy action spectra.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument(
        "--env",
        nargs="+",
        default=None,
        help="Gymnasium env id(s), e.g. Ant-v5 Humanoid-v5: one per --policy (None: each policy's "
        "own env), or alone for the packaged policies",
    )
    p.add_argument(
        "--policy",
        nargs="+",
        default=None,
        help="the agents: SB3 zip, policy folder, rl-zoo3 run folder, or zoo log root with --algo; "
        "an env may have several (None: the packaged policy of each --env)",
    )
    p.add_argument(
        "--algo",
        default=None,
        choices=ALGOS,
        help="algorithm of the agents: picks the run in a zoo log root (None: inferred)",
    )
    p.add_argument("--seeds", type=int, default=100, help="episodes (reset seeds 0..n-1) per agent")
    p.add_argument(
        "--max-steps", type=int, default=None, help="cap on episode length (None: env limit)"
    )
    p.add_argument(
        "--nperseg",
        nargs="+",
        default=["auto"],
        help="Welch segment length: one value or one per agent; 'auto' (default): the largest "
        "power of two <= 256 that 75%% of the episodes reach",
    )
    p.add_argument(
        "--band",
        nargs=2,
        type=float,
        default=None,
        metavar=("LO_HZ", "HI_HZ"),
        help="frequency band of the fit (default: all 0 < f < Nyquist)",
    )
    p.add_argument(
        "--max-order", type=int, default=10, help="low-pass orders searched: 1..max-order"
    )
    p.add_argument(
        "--norm",
        nargs="+",
        choices=NORMS,
        default=list(NORMS),
        help="norm(s) minimised by the fit: log10 spectra and/or linear spectra",
    )
    p.add_argument(
        "--out", default="spectral/results", help="folder for fits.csv, fits.json, spectra.csv"
    )
    p.add_argument(
        "--figure", default="docs/figures/spectral.png", help="log-log figure of the fits"
    )
    p.add_argument(
        "--readme",
        default=None,
        help="write the Markdown section here: between the spectral-fit markers of a file that has "
        "them, else as a file of its own (the docs page: python docs/generate.py)",
    )
    p.add_argument(
        "--bootstrap",
        type=int,
        default=100,
        help="resamples of each agent's episodes refitted for the verdicts' 95%% intervals "
        "(0: none)",
    )
    p.add_argument("--bootstrap-seed", type=int, default=0, help="seed of the bootstrap resampling")
    p.add_argument("--no-progress", action="store_true", help="hide the progress bars")
    a = p.parse_args(argv)
    try:
        a.nperseg = [n if n == "auto" else int(n) for n in a.nperseg]
    except ValueError:
        p.error(f"--nperseg {a.nperseg}: each value must be an integer or 'auto'")
    if a.max_order < 1:
        p.error(f"--max-order={a.max_order} must be >= 1")
    if a.bootstrap < 0:
        p.error(f"--bootstrap={a.bootstrap} must be >= 0 (0: no bootstrap)")
    if a.env is None and a.policy is None:
        p.error("pass --env, --policy or both")
    if a.env is not None and a.policy is not None and len(a.env) != len(a.policy):
        p.error(
            f"--env has {len(a.env)} ids but --policy has {len(a.policy)} agents: give one env per "
            "policy, or leave --env out to use each policy's own env"
        )
    cli = " ".join(sys.argv[1:] if argv is None else argv)
    import gymnasium

    for env in a.env or []:
        try:
            gymnasium.spec(env)
        except gymnasium.error.Error as e:
            print(f"error: --env {env}: {e}", file=sys.stderr)
            return 2
    try:
        rows = run(
            a.env,
            a.policy,
            seeds=a.seeds,
            max_steps=a.max_steps,
            nperseg=a.nperseg,
            band=a.band,
            orders=range(1, a.max_order + 1),
            out=a.out,
            figure=a.figure,
            readme=a.readme,
            progress=not a.no_progress,
            cli=cli,
            norms=a.norm,
            algo=a.algo,
            bootstrap=a.bootstrap,
            bootstrap_seed=a.bootstrap_seed,
        )
    except (
        FileNotFoundError,
        ValueError,
    ) as e:  # user input: missing policy, unknown env, bad options, readme
        print(f"error: {e}", file=sys.stderr)
        return 2
    for r in rows:
        print(
            f"{r['env']:>12} {r['agent']:>22} {r['norm']:>6} {r['family']:>8} "
            f"sigma={r['sigma']:.3g} beta={r['beta']} "
            f"cutoff={r['cutoff_hz']} order={r['order']} res_rms={r['residual_rms']:.3f}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
