"""F1TENTH oval time trial (the paper's racing task) with a torch-native car and track.

The planner uses the dynamic single-track car (:class:`torch_lpmppi.models.SingleTrackCar`)
with dt = 50 ms (five 10 ms Euler sub-steps) and horizon H = 30; the simulated "real" car runs
the same model at ~5 ms Euler sub-steps with perturbed tires (model mismatch, see
``REAL_TIRE_MISMATCH``) and receives a new control at 30 Hz. The running cost is the paper's

    c = -v_f + 100 log(1 + exp(-100 (T_w/2 - |n|))) + 100 max(|beta| - 0.3, 0) + 2 (psi - theta)^2

with ``v_f`` the speed along the centerline (``ds/dt`` of the Frenet frame), ``n`` the lateral
offset, ``beta`` the body sideslip angle and ``psi - theta`` the heading error to the
centerline (wrapped to [-pi, pi)). A trial reports the distance covered along the centerline in
``duration_s`` seconds.

``racing_trial`` is the per-trial evaluation (several runs are simulated at once: one
controller with ``batch_size = runs``; controllers come from ``experiments.methods``);
``main`` is the study driver. With ``--tune-trials K`` it first tunes every method for every N
with Optuna TPE (``experiments.engine``: one study per (method, N) on a storage URL, default
``<out>/optuna.db``, resumable, exactly K COMPLETE trials; objective = mean distance of a short
batched trial on tuning seeds, a run that leaves the track scoring 0, see :class:`TuneSettings`), writes ``tuned_params.json`` and
evaluates the best parameters with the 15-run x 30 s protocol; with ``--tune-trials 0`` (the
default) it evaluates the fixed, hand-tuned ``DEFAULT_PARAMS``. Examples::

    python -m experiments.racing --runs 15 --num-samples 10 50 --out results/racing
    python -m experiments.racing --tune-trials 50 --out results/racing-tuned   # the paper's budget
"""

from __future__ import annotations

import argparse
import json
import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch

import torch_lpmppi as lp
from experiments.tasks.racing import REAL_TIRE_MISMATCH, RacingConfig, RacingTask
from torch_lpmppi.models import OvalTrack

__all__ = [
    "RacingConfig", "RacingTask", "racing_trial", "DEFAULT_PARAMS", "METHOD_NAMES",
    "REAL_TIRE_MISMATCH", "SEARCH_SPACE", "TuneSettings", "search_space_for", "tune_study_name", "tune_plan", "tune",
    "main",
]

METHOD_NAMES = ("MPPI", "LP-MPPI", "ColoredMPPI", "SCP-MPPI", "SMPPI")

#: Fixed, hand-tuned per-method parameters (sigma per control: steering [rad], acceleration [m/s^2];
#: for SMPPI sigma is on the control *derivative*, per second). Chosen by hand among 2-7 settings per
#: method on 10 s trials (4 runs, seed 1, N = 10 and 50); see experiments/README_racing.md.
DEFAULT_PARAMS: dict[str, dict] = {
    "MPPI": dict(temperature=0.5, sigma=[0.1, 2.0]),
    "LP-MPPI": dict(temperature=0.5, sigma=[0.1, 2.0], cutoff_hz=3.0, order=2),
    "ColoredMPPI": dict(temperature=0.5, sigma=[0.1, 2.0], beta=1.0),
    "SCP-MPPI": dict(temperature=0.5, sigma=[0.1, 2.0], num_knots=8),
    "SMPPI": dict(temperature=0.5, sigma=[2.0, 40.0], smoothness_weight=0.01),
}
HORIZON = 30


_TASKS: dict[str, RacingTask] = {}


def _task(config: RacingConfig | None, compile: bool = False) -> RacingTask:
    """One RacingTask per distinct configuration (so compiled planner functions are reused)."""
    key = json.dumps(asdict(config if config is not None else RacingConfig()), sort_keys=True) + str(compile)
    if key not in _TASKS:
        _TASKS[key] = RacingTask(config, compile=compile)
    return _TASKS[key]


def racing_trial(method: str, params: dict, num_samples: int, seed: int, duration_s: float = 30.0, *,
                 runs: int = 1, config: RacingConfig | None = None, progress: bool = False,
                 record: bool = False, build_controller=None, compile: bool = False) -> dict:
    """Simulate ``runs`` time trials of ``duration_s`` seconds with one batched controller.

    Parameters
    ----------
    method : str
        One of ``METHOD_NAMES``.
    params : dict
        Method parameters (``temperature``, ``sigma`` (2,) and the method's own, see ``DEFAULT_PARAMS``).
    num_samples : int
        Rollouts N per control step.
    seed : int
        Seeds the controller's generator and the start offsets.
    duration_s : float
        Length of each trial [s].
    runs : int
        Number of independent runs simulated together (controller ``batch_size``).
    config : RacingConfig, optional
    progress : bool
        Show a tqdm bar over control steps.
    record : bool
        Also return the trajectories ``states (T+1, runs, 7)`` and ``controls (T, runs, 2)`` (numpy).
    build_controller : callable, optional
        Replacement for ``experiments.methods.build_controller`` (same signature).
    compile : bool
        Plan with ``torch.compile``-d dynamics and cost (see :meth:`RacingTask.planner_functions`).

    Returns
    -------
    dict
        ``distance_m`` (mean over runs), ``laps`` (mean), ``off_track_steps`` (total), and per run
        ``distances_m, laps_per_run, off_track_per_run`` and ``mssd_per_run`` (MSSD of both controls,
        per-step second differences, ``dt = 1``; dominated by the acceleration in m/s^2),
        ``mssd_steer_per_run`` (steering only, rad^2) (lists); ``plan_ms`` (median time of one
        batched plan call), ``wall_s``.
    """
    if not (math.isfinite(duration_s) and duration_s > 0):
        raise ValueError(f"duration_s must be finite and > 0, got {duration_s!r}")
    if isinstance(runs, bool) or int(runs) != runs or runs < 1:
        raise ValueError(f"runs must be an integer >= 1, got {runs!r}")
    task = _task(config, compile)
    cfg = task.config
    car = task.planner_car
    dynamics, running_cost = task.planner_functions()
    if build_controller is None:
        from experiments.methods import build_controller as build
    else:
        build = build_controller
    ctrl = build(method, params, dynamics=dynamics, running_cost=running_cost, nu=2, horizon=HORIZON,
                 num_samples=num_samples, dt=cfg.plan_dt, u_min=car.u_min, u_max=car.u_max,
                 batch_size=runs, seed=seed)
    ctrl.reset(seed)
    steps = int(round(duration_s * cfg.control_hz))
    x = task.initial_state(runs, seed)
    s_prev = task.track.to_frenet(x[:, 0], x[:, 1])[0]
    travelled = torch.zeros(runs, dtype=torch.float64)
    off_track = torch.zeros(runs, dtype=torch.long)
    states, controls, plan_s = [x.clone()], [], []
    t0 = time.perf_counter()
    it = range(steps)
    if progress:
        from tqdm import tqdm

        it = tqdm(it, desc=f"{method} N={num_samples}", leave=False)
    for _ in it:
        tp = time.perf_counter()
        u = ctrl(x)
        plan_s.append(time.perf_counter() - tp)
        x = task.real_car.dynamics(x, u)
        s, n, _ = task.track.to_frenet(x[:, 0], x[:, 1])
        travelled += task.track.progress(s_prev, s).double()
        s_prev = s
        off_track += (n.abs() > task.track.width / 2).long()
        states.append(x.clone())
        controls.append(u.clone())
    wall = time.perf_counter() - t0
    U = torch.stack(controls).double().numpy()  # (T, runs, 2)
    dist = travelled.numpy()
    mssd = [lp.metrics.mssd(U[:, b], dt=1.0) for b in range(runs)] if steps >= 3 else [float("nan")] * runs
    mssd_steer = [lp.metrics.mssd(U[:, b, 0], dt=1.0) for b in range(runs)] if steps >= 3 else [float("nan")] * runs
    out = dict(
        method=method, num_samples=int(num_samples), seed=int(seed), duration_s=float(duration_s), runs=int(runs),
        distance_m=float(dist.mean()), laps=float(dist.mean() / task.track.length),
        off_track_steps=int(off_track.sum()),
        distances_m=dist.tolist(), laps_per_run=(dist / task.track.length).tolist(),
        off_track_per_run=off_track.tolist(), mssd_per_run=mssd, mssd_steer_per_run=mssd_steer,
        plan_ms=float(np.median(plan_s) * 1e3), wall_s=wall,
    )
    if record:
        out["states"] = torch.stack(states).double().numpy()
        out["controls"] = U
    return out


# --- plots ------------------------------------------------------------------------------------
def plot_box(rows: list[dict], path: Path) -> None:
    """Box plot of the distance per run, one panel per N, methods side by side (paper's figure)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ns = sorted({r["num_samples"] for r in rows})
    methods = [m for m in METHOD_NAMES if any(r["method"] == m for r in rows)]
    fig, axes = plt.subplots(1, len(ns), figsize=(3.2 * len(ns) + 1, 3.2), squeeze=False)
    for ax, n in zip(axes[0], ns):
        data = [[r["distance_m"] for r in rows if r["method"] == m and r["num_samples"] == n] for m in methods]
        ax.boxplot(data)
        ax.set_xticks(range(1, len(methods) + 1), methods)
        ax.set_title(f"N = {n}")
        ax.set_ylabel("distance in 30 s [m]" if n == ns[0] else "")
        ax.tick_params(axis="x", labelrotation=30, labelsize=8)
        ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_lines(track: OvalTrack, lines: dict[str, np.ndarray], path: Path, title: str = "") -> None:
    """Driven lines ``{label: (T, 7) states}`` on the track, one panel per label, coloured by speed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    inner, outer, center = (b.numpy() for b in track.boundaries())
    k = len(lines)
    cols = min(k, 3)
    rows = math.ceil(k / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.0 * cols + 1.2, 1.9 * rows + 0.5), squeeze=False)
    vmax = max(float(np.hypot(x[:, 3], x[:, 4]).max()) for x in lines.values())
    sc = None
    for ax, (label, states) in zip(axes.flat, lines.items()):
        ax.plot(inner[:, 0], inner[:, 1], "k-", lw=1.0)
        ax.plot(outer[:, 0], outer[:, 1], "k-", lw=1.0)
        ax.plot(center[:, 0], center[:, 1], "k:", lw=0.6)
        speed = np.hypot(states[:, 3], states[:, 4])
        sc = ax.scatter(states[:, 0], states[:, 1], c=speed, s=0.6, cmap="viridis", vmin=0, vmax=vmax)
        ax.set_aspect("equal")
        ax.set_title(label, fontsize=9)
        ax.set_xticks([])
        ax.set_yticks([])
    for ax in list(axes.flat)[k:]:
        ax.axis("off")
    if sc is not None:
        fig.colorbar(sc, ax=axes, label="speed [m/s]", shrink=0.8)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.savefig(path, dpi=100)
    plt.close(fig)


# --- tuning -----------------------------------------------------------------------------------
#: Search ranges of the racing study per method: sigma per control [steering rad, acceleration
#: m/s^2] (SMPPI: of the control derivative, per second); the other parameters keep the
#: registry's nominal ranges (``experiments.methods``; cutoff <= 0.95 x Nyquist = 9.5 Hz,
#: knots <= H - 1 = 29).
SEARCH_SPACE: dict[str, dict] = {
    "MPPI": {"sigma": [(0.02, 0.4), (0.5, 8.0)]},
    "LP-MPPI": {"sigma": [(0.02, 0.4), (0.5, 8.0)]},
    "ColoredMPPI": {"sigma": [(0.02, 0.4), (0.5, 8.0)]},
    "SCP-MPPI": {"sigma": [(0.02, 0.4), (0.5, 8.0)]},
    "SMPPI": {"sigma": [(0.2, 8.0), (4.0, 160.0)]},
}

#: Tuning trials use seeds ``TUNE_SEED_OFFSET + seed`` (start offsets and controller noise), the
#: evaluation ``seed``: the evaluated runs are never the ones the parameters were chosen on.
TUNE_SEED_OFFSET = 10_000


@dataclass
class TuneSettings:
    """What a racing tuning study depends on (its identity; JSON-serialisable).

    Attributes
    ----------
    n_trials : int
        COMPLETE TPE trials per (method, N).
    duration_s : float
        Length of a tuning trial [s].
    runs : int
        Runs per tuning trial (one batched controller); the objective is their mean distance.
    seed : int
        Tuning seed = ``TUNE_SEED_OFFSET + seed``.
    tune_temperature : bool
        Also search the temperature in [1e-3, 10] (log); otherwise it is fixed at the method's
        ``temperature`` in ``base_params``.
    base_params : {method: params}
        Fixed values (the temperature when not tuned) and the fallback for untuned entries.
    sampler_seed, startup_trials : int
        TPE seed and number of random trials before TPE models the objective.
    compile : bool
        Plan with ``torch.compile``-d dynamics and cost.
    """

    n_trials: int
    duration_s: float = 10.0
    runs: int = 4
    seed: int = 0
    tune_temperature: bool = False
    base_params: dict = field(default_factory=lambda: {k: dict(v) for k, v in DEFAULT_PARAMS.items()})
    sampler_seed: int = 0
    startup_trials: int = 10
    compile: bool = False

    def __post_init__(self):
        if isinstance(self.n_trials, bool) or int(self.n_trials) != self.n_trials or self.n_trials < 1:
            raise ValueError(f"n_trials must be an integer >= 1, got {self.n_trials!r}")
        if not (math.isfinite(self.duration_s) and self.duration_s > 0):
            raise ValueError(f"duration_s must be finite and > 0, got {self.duration_s!r}")
        if isinstance(self.runs, bool) or int(self.runs) != self.runs or self.runs < 1:
            raise ValueError(f"runs must be an integer >= 1, got {self.runs!r}")
        if isinstance(self.startup_trials, bool) or int(self.startup_trials) != self.startup_trials or self.startup_trials < 0:
            raise ValueError(f"startup_trials must be an integer >= 0, got {self.startup_trials!r}")


def search_space_for(method: str, tune_temperature: bool = False) -> dict:
    """The racing search space of ``method`` ``{name: (kind, low, high, log)}`` (H = 30, dt = 50 ms)."""
    from optuna.distributions import IntDistribution

    from experiments.methods import Context, search_space

    cfg = RacingConfig()
    space = search_space(method, Context(cfg.plan_dt, HORIZON), tune_temperature=tune_temperature,
                         overrides=SEARCH_SPACE.get(method, {}))
    return {k: ("int" if isinstance(d, IntDistribution) else "float", d.low, d.high, d.log) for k, d in space.items()}


def tune_study_name(settings: TuneSettings, method: str, num_samples: int) -> str:
    """Study name of (method, N): equal settings resume the same study (identity hash)."""
    from experiments.config import identity_hash

    payload = dict(method=method, num_samples=int(num_samples), duration_s=float(settings.duration_s),
                   runs=int(settings.runs), seed=int(settings.seed), tune_temperature=bool(settings.tune_temperature),
                   fixed=_fixed_params(settings, method), space=search_space_for(method, settings.tune_temperature),
                   sampler_seed=int(settings.sampler_seed), racing_config=asdict(RacingConfig()))
    return f"racing|tune|{method}|N{int(num_samples)}|{identity_hash(payload)}"


def _fixed_params(settings: TuneSettings, method: str) -> dict:
    """The entries of ``base_params[method]`` that the tuner does not search."""
    searched = {k.partition("[")[0] for k in search_space_for(method, settings.tune_temperature)}
    return {k: v for k, v in settings.base_params.get(method, {}).items() if k not in searched}


def tuned_params(settings: TuneSettings, method: str, params: dict) -> dict:
    """A full parameter set: ``base_params[method]`` updated with the (unflattened) tuned values."""
    from experiments.methods import unflatten_params

    return {**settings.base_params.get(method, {}), **unflatten_params(params)}


def _tune_objective(settings: TuneSettings, method: str, num_samples: int, params: dict):
    full = tuned_params(settings, method, params)  # unflattens sigma[0], sigma[1]
    r = racing_trial(method, full, num_samples, TUNE_SEED_OFFSET + settings.seed, settings.duration_s,
                     runs=settings.runs, compile=settings.compile)
    # A run that leaves the track would have crashed the real car: it scores 0 while tuning.
    scores = [d if off == 0 else 0.0 for d, off in zip(r["distances_m"], r["off_track_per_run"])]
    return float(np.mean(scores)), dict(distances_m=r["distances_m"], off_track_steps=r["off_track_steps"],
                                        plan_ms=r["plan_ms"], wall_s=r["wall_s"])


def tune_plan(settings: dict, methods: list, num_samples: list):
    """Engine plan (``experiments.engine``): one TPE :class:`~experiments.engine.TuneTask` per
    (method, N); built from JSON-able arguments so that worker processes can rebuild it."""
    from functools import partial

    from experiments.engine import Plan, TuneTask

    st = TuneSettings(**settings)
    from optuna.distributions import FloatDistribution, IntDistribution

    def dist(kind, lo, hi, log):
        return IntDistribution(int(lo), int(hi), log=log) if kind == "int" else FloatDistribution(lo, hi, log=log)

    tasks = [TuneTask(tune_study_name(st, m, n), st.n_trials,
                      {k: dist(*v) for k, v in search_space_for(m, st.tune_temperature).items()},
                      partial(_tune_objective, st, m, n), st.sampler_seed, min(st.startup_trials, st.n_trials),
                      label=f"{m} N={n}")
             for n in num_samples for m in methods]
    return Plan(tune=tasks)


def tune(settings: TuneSettings, methods, num_samples, storage_url: str, workers: int = 1,
         progress: bool = True) -> dict:
    """Run (or resume) the tuning studies; exactly ``settings.n_trials`` COMPLETE trials each.

    Returns ``{method: {str(N): {"params", "best_distance_m", "trials", "study", "best_trial"}}}``
    (``params`` is the full parameter set passed to :func:`racing_trial`).
    """
    import optuna
    from optuna.trial import TrialState

    from experiments.engine import best_trial, open_storage, run_plan

    args = dict(settings=asdict(settings), methods=list(methods), num_samples=[int(n) for n in num_samples])
    run_plan("experiments.racing:tune_plan", args, storage_url, workers=workers, progress=progress)
    storage = open_storage(storage_url)
    out: dict = {}
    for m in methods:
        for n in num_samples:
            name = tune_study_name(settings, m, n)
            best = best_trial(storage, name)
            done = len(optuna.load_study(study_name=name, storage=storage).get_trials(deepcopy=False, states=(TrialState.COMPLETE,)))
            out.setdefault(m, {})[str(int(n))] = dict(
                params=tuned_params(settings, m, best.params), best_distance_m=float(best.value),
                best_trial=int(best.number), trials=done, study=name)
    return out


# --- driver -----------------------------------------------------------------------------------
def main(argv=None) -> list[dict]:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--runs", type=int, default=15, help="runs per method and N (simulated as one batch)")
    ap.add_argument("--num-samples", type=int, nargs="+", default=[10, 50])
    ap.add_argument("--methods", nargs="+", default=list(METHOD_NAMES), choices=METHOD_NAMES)
    ap.add_argument("--duration", type=float, default=30.0, help="trial length [s]")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=1, help="torch intra-op threads")
    ap.add_argument("--params", type=str, default=None, help="JSON file {method: params} overriding DEFAULT_PARAMS")
    ap.add_argument("--out", type=Path, default=Path("results/racing"))
    ap.add_argument("--no-plots", action="store_true")
    ap.add_argument("--progress", action="store_true")
    ap.add_argument("--compile", action="store_true", help="torch.compile the planner's dynamics and cost")
    tg = ap.add_argument_group("tuning (Optuna TPE per method and N; 0 trials: DEFAULT_PARAMS / --params)")
    tg.add_argument("--tune-trials", type=int, default=0, help="COMPLETE trials per (method, N); the paper used 50")
    tg.add_argument("--tune-duration", type=float, default=10.0, help="length of a tuning trial [s]")
    tg.add_argument("--tune-runs", type=int, default=4, help="runs per tuning trial (objective: their mean distance)")
    tg.add_argument("--tune-temperature", action="store_true", help="also tune the temperature")
    tg.add_argument("--startup-trials", type=int, default=10, help="random trials before TPE")
    tg.add_argument("--storage", type=str, default=None, help="Optuna storage URL (default sqlite:///<out>/optuna.db)")
    tg.add_argument("--workers", type=int, default=1, help="local tuning worker processes sharing the storage")
    args = ap.parse_args(argv)
    if args.tune_trials < 0:
        raise ValueError(f"--tune-trials must be >= 0, got {args.tune_trials}")
    torch.set_num_threads(args.threads)
    params = {k: dict(v) for k, v in DEFAULT_PARAMS.items()}
    if args.params:
        params.update(json.loads(Path(args.params).read_text()))
    args.out.mkdir(parents=True, exist_ok=True)
    # params_for[(method, N)]: the tuned parameters, or the fixed ones
    params_for = {(m, n): params[m] for m in args.methods for n in args.num_samples}
    tuning = None
    if args.tune_trials > 0:
        from experiments.engine import default_storage_url

        settings = TuneSettings(args.tune_trials, args.tune_duration, args.tune_runs, args.seed, args.tune_temperature,
                                params, startup_trials=args.startup_trials, compile=args.compile)
        url = args.storage or default_storage_url(str(args.out))
        t_tune = time.perf_counter()
        tuning = tune(settings, args.methods, args.num_samples, url, workers=args.workers, progress=args.progress)
        tune_wall = time.perf_counter() - t_tune
        for m, by_n in tuning.items():
            for n, rec in by_n.items():
                params_for[(m, int(n))] = rec["params"]
                print(f"tuned {m:12s} N={n:>3s}: best {rec['best_distance_m']:6.2f} m over {rec['trials']} trials "
                      f"-> {json.dumps(rec['params'])}", flush=True)
        (args.out / "tuned_params.json").write_text(json.dumps(
            dict(settings=asdict(settings), storage=_hide_password(url), tune_wall_s=tune_wall,
                 search_space={m: search_space_for(m, args.tune_temperature) for m in args.methods}, tuned=tuning),
            indent=2))
        print(f"tuning wall time {tune_wall:.0f} s (this invocation)", flush=True)

    rows, summaries, lines = [], [], {}
    t_all = time.perf_counter()
    for n in args.num_samples:
        for m in args.methods:
            res = racing_trial(m, params_for[(m, n)], n, args.seed, args.duration, runs=args.runs,
                               progress=args.progress, record=True, compile=args.compile)
            for b in range(args.runs):
                rows.append(dict(method=m, num_samples=n, run=b, distance_m=res["distances_m"][b],
                                 laps=res["laps_per_run"][b], off_track_steps=res["off_track_per_run"][b],
                                 mssd=res["mssd_per_run"][b], mssd_steer=res["mssd_steer_per_run"][b]))
            d = np.asarray(res["distances_m"])
            summaries.append(dict(method=m, num_samples=n, median_m=float(np.median(d)), mean_m=float(d.mean()),
                                  min_m=float(d.min()), max_m=float(d.max()), off_track_steps=res["off_track_steps"],
                                  mssd_median=float(np.median(res["mssd_per_run"])),
                                  mssd_steer_median=float(np.median(res["mssd_steer_per_run"])), plan_ms=res["plan_ms"],
                                  wall_s=res["wall_s"]))
            if n == max(args.num_samples):
                lines[m] = res["states"][:, 0]
            print(f"{m:12s} N={n:3d}  median {np.median(d):6.2f} m  [{d.min():6.2f}, {d.max():6.2f}]  "
                  f"off-track steps {res['off_track_steps']:4d}  plan {res['plan_ms']:.1f} ms  ({res['wall_s']:.0f} s)", flush=True)
    total = time.perf_counter() - t_all

    with open(args.out / "distances.csv", "w") as f:
        f.write("method,num_samples,run,distance_m,laps,off_track_steps,mssd,mssd_steer\n")
        for r in rows:
            f.write(f"{r['method']},{r['num_samples']},{r['run']},{r['distance_m']:.4f},{r['laps']:.4f},"
                    f"{r['off_track_steps']},{r['mssd']:.6g},{r['mssd_steer']:.6g}\n")
    cfg = dict(args=vars(args) | {"out": str(args.out), "params": args.params}, racing_config=asdict(RacingConfig()),
               method_params={m: {str(n): params_for[(m, n)] for n in args.num_samples} for m in args.methods},
               tuned=tuning is not None, total_wall_s=total, summary=summaries)
    (args.out / "summary.json").write_text(json.dumps(cfg, indent=2, default=str))
    print(_markdown_table(summaries))
    print(f"total wall time {total:.0f} s")
    if not args.no_plots:
        plot_box(rows, args.out / "racing_box.png")
        n_max = max(args.num_samples)
        plot_lines(RacingTask().track, lines, args.out / "racing_line.png", title=f"driven line of run 0, N = {n_max}, {args.duration:g} s")
    return rows


def _hide_password(url: str) -> str:
    from experiments.runner import hide_password as hide

    return hide(url)


def _markdown_table(summaries: list[dict]) -> str:
    head = ("| method | N | median [m] | mean [m] | min [m] | max [m] | off-track steps | MSSD (median) "
            "| steering MSSD (median) | plan [ms] |\n")
    head += "|---|---|---|---|---|---|---|---|---|---|\n"
    return head + "".join(
        f"| {s['method']} | {s['num_samples']} | {s['median_m']:.2f} | {s['mean_m']:.2f} | {s['min_m']:.2f} | "
        f"{s['max_m']:.2f} | {s['off_track_steps']} | {s['mssd_median']:.4f} | {s['mssd_steer_median']:.2e} | "
        f"{s['plan_ms']:.1f} |\n" for s in summaries
    )


if __name__ == "__main__":
    main()
