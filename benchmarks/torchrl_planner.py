"""This library's planner beside torchrl's ``MPPIPlanner``, both planning through one torchrl env.

The world model is torchrl's stateless ``PendulumEnv`` (batch-unlocked, ``batch_size=()``), the
env torchrl's planners are written for. Both planners get the same horizon ``H``, candidates
``N`` and updates per call; torchrl's planner weights all ``N`` candidates (``top_k = N``) by
``exp(advantage / temperature)`` with the advantage the horizon's summed reward (a return-to-go
module), which is MPPI's weighting; this library's ``LPMPPIPlanner`` weights by
``softmax(-cost / temperature)`` with cost = minus that sum, with white noise (MPPI) and
low-pass noise (LP-MPPI). Differences that remain by design: torchrl's planner restarts from a
zero mean and unit std every call and adapts the std over its updates; ours keeps a warm start.

Two measurements, each paired in one process:

* **time per plan**: every repetition calls each planner once on the same fresh state, in an
  order that rotates between repetitions; the table gives the median and each planner's median
  ratio to torchrl's planner (per-repetition ratios, so machine load cancels). The floor row
  steps the env's own transition ``_step`` on the ``N`` rows as many times as a plan does,
  with no planner around it: what any planner through this env pays at least;
* **closed loop**: ``--episodes`` swing-ups from the same random initial states, ``--steps``
  steps each, in the real env; the return is the summed env reward (higher is better).

Usage::

    python -m benchmarks.torchrl_planner [--num-candidates 100 1000] [--horizon 20]
        [--optim-steps 1] [--reps 30] [--episodes 4] [--steps 100] [--temperature 10]
        [--json out.json]
"""

from __future__ import annotations

import argparse
import datetime
import json
import platform
import statistics
import time

import torch
from torch import nn
from tqdm.auto import tqdm

import torch_lpmppi as lp

try:
    from tensordict import TensorDictBase
    from torchrl.envs import PendulumEnv
    from torchrl.modules.planners import MPPIPlanner

    from torch_lpmppi.integrations.torchrl import LPMPPIPlanner
except ImportError as exc:  # pragma: no cover - the message is the point
    raise SystemExit(f"this benchmark needs torchrl: pip install 'torch-lpmppi[torchrl]' ({exc})")


class ReturnToGo(nn.Module):
    """Advantage module for torchrl's planner: the reward summed from each step to the horizon."""

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        reward = td.get(("next", "reward"))
        td.set("advantage", reward.flip(-2).cumsum(-2).flip(-2))
        return td


def cpu_name() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def planners(env, n: int, h: int, steps: int, temperature: float, seed: int) -> dict:
    """The planners compared, built fresh (``seed`` fixes this library's draws)."""
    dt = float(env.gen_params()["params", "dt"])
    return {
        "torchrl MPPIPlanner": MPPIPlanner(
            env,
            ReturnToGo(),
            temperature=1.0 / temperature,
            planning_horizon=h,
            optim_steps=steps,
            num_candidates=n,
            top_k=n,
        ),
        "LPMPPIPlanner, white": LPMPPIPlanner(
            env, h, n, sampler=lp.White(1.0), temperature=temperature, optim_steps=steps, seed=seed
        ),
        "LPMPPIPlanner, low-pass": LPMPPIPlanner(
            env,
            h,
            n,
            sampler=lp.LowPass(1.0, cutoff_hz=2.0, order=2, dt=dt),
            temperature=temperature,
            optim_steps=steps,
            seed=seed,
        ),
    }


class BareSteps:
    """The floor: ``optim_steps * H`` calls of the env's own ``_step`` on ``N`` rows, no planner."""

    def __init__(self, env, n: int, h: int, steps: int):
        self.env, self.n, self.calls = env, n, h * steps

    def __call__(self, state):
        td = state.unsqueeze(0).expand(self.n).clone(False)
        action = torch.zeros(self.n, *self.env.action_spec.shape)
        for _ in range(self.calls):
            td.set("action", action)
            td = self.env._step(td)
        return td


def time_per_plan(
    env, n: int, h: int, steps: int, temperature: float, reps: int, progress: bool
) -> dict:
    made = {
        **planners(env, n, h, steps, temperature, seed=0),
        "bare env _step loop (floor)": BareSteps(env, n, h, steps),
    }
    names = list(made)
    times = {name: [] for name in names}
    gen = torch.Generator().manual_seed(0)
    for rep in tqdm(range(reps + 2), desc=f"time N={n}", disable=not progress, leave=False):
        torch.manual_seed(int(torch.randint(0, 2**31, (1,), generator=gen)))
        state = env.reset()
        order = names[rep % len(names) :] + names[: rep % len(names)]
        for name in order:
            td = state.clone()
            t0 = time.perf_counter()
            made[name](td)
            if rep >= 2:  # two warm-up rounds
                times[name].append(time.perf_counter() - t0)
    ref = times[names[0]]
    return {
        name: {
            "ms": 1e3 * statistics.median(t),
            "vs_torchrl": statistics.median(a / b for a, b in zip(t, ref)),
        }
        for name, t in times.items()
    }


def closed_loop(
    env, n: int, h: int, steps: int, temperature: float, episodes: int, length: int, progress: bool
) -> dict:
    returns = {}
    for ep in tqdm(range(episodes), desc=f"episodes N={n}", disable=not progress, leave=False):
        torch.manual_seed(1000 + ep)
        start = env.reset()
        for name, planner in planners(env, n, h, steps, temperature, seed=ep).items():
            torch.manual_seed(2000 + ep)  # torchrl's planner draws from the global generator
            td = env.rollout(length, planner, tensordict=start.clone(), auto_reset=False)
            returns.setdefault(name, []).append(float(td["next", "reward"].sum()))
    return {
        name: {"return_mean": statistics.fmean(r), "return_std": statistics.pstdev(r), "returns": r}
        for name, r in returns.items()
    }


def main(argv=None) -> list:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--num-candidates", type=int, nargs="+", default=[100, 1000])
    p.add_argument("--horizon", type=int, default=20)
    p.add_argument("--optim-steps", type=int, default=1)
    p.add_argument(
        "--temperature",
        type=float,
        default=10.0,
        help="this library's lambda; torchrl's is 1 / lambda",
    )
    p.add_argument("--reps", type=int, default=30)
    p.add_argument("--episodes", type=int, default=4)
    p.add_argument("--steps", type=int, default=100)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--json", default=None)
    p.add_argument("--no-progress", action="store_true")
    args = p.parse_args(argv)
    for name in ("horizon", "optim_steps", "reps", "threads"):
        if getattr(args, name) < 1:
            raise ValueError(f"--{name.replace('_', '-')} must be >= 1, got {getattr(args, name)}")
    torch.set_num_threads(args.threads)
    env = PendulumEnv()
    rows = []
    for n in args.num_candidates:
        if n < 2:
            raise ValueError(f"--num-candidates must be >= 2, got {n}")
        timing = time_per_plan(
            env,
            n,
            args.horizon,
            args.optim_steps,
            args.temperature,
            args.reps,
            not args.no_progress,
        )
        quality = (
            closed_loop(
                env,
                n,
                args.horizon,
                args.optim_steps,
                args.temperature,
                args.episodes,
                args.steps,
                not args.no_progress,
            )
            if args.episodes > 0
            else {}
        )
        for name in timing:
            rows.append(
                {
                    "planner": name,
                    "N": n,
                    "H": args.horizon,
                    "optim_steps": args.optim_steps,
                    **timing[name],
                    **quality.get(name, {}),
                }
            )
    print(f"| planner | N | ms per plan | vs torchrl (paired) | return over {args.steps} steps |")
    print("|---|---:|---:|---:|---:|")
    for r in rows:
        ret = f"{r['return_mean']:.1f} +- {r['return_std']:.1f}" if "return_mean" in r else "-"
        print(f"| {r['planner']} | {r['N']} | {r['ms']:.2f} | {r['vs_torchrl']:.3f} | {ret} |")
    if args.json:
        meta = {
            "command": "python -m benchmarks.torchrl_planner "
            + " ".join(argv if argv is not None else []),
            "date": datetime.date.today().isoformat(),
            "cpu": cpu_name(),
            "threads": args.threads,
            "torch": torch.__version__,
            "torchrl": __import__("torchrl").__version__,
        }
        with open(args.json, "w") as f:
            json.dump({"machine": meta, "rows": rows}, f, indent=1)
    return rows


if __name__ == "__main__":
    import sys

    main(sys.argv[1:])
