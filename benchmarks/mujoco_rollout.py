"""Planning-step time of MPPI with the MuJoCo model vs the physics floor and the peers' \
env.step loop.

For each environment (Ant-v5 and Humanoid-v5 by default), N=100 samples, H=15 steps, B=1:

* ``controller``: median wall time of one ``lp.MPPI(model=MujocoModel(...))(state)`` call
  (sampling, clipping, the threaded rollout with exact rewards, the weighted update);
* ``(a) bare rollout``: one ``mujoco.rollout`` call on the same thread pool size, over the same
  controls the controller just evaluated (each repeated frame_skip times), from the same state,
  computing nothing else: the physical floor;
* ``(a) 1 thread``: the same bare rollout on the calling thread only, which shows how much the
  thread pool can give on the machine it runs on, under its load at the time (on a loaded machine:
  little);
* ``(b) env.step loop``: what public MPPI code does: for each sample restore the env's full
  physics state (``mj_setState`` + ``mj_forward``, as ``env.set_state`` does) and call
  ``env.step`` H times in Python, summing rewards until termination.

The four are paired: every repetition times each of them once, back to back, in an order rotated
by one from repetition to repetition (each entry runs first, second, ... equally often), and a
ratio is the median over repetitions of the ratio within a repetition, which cancels load that
drifts over the run (timed in blocks of their own instead, the Ant ctrl/(a) of three runs spread
over 1.14-1.28 on a 2-core AMD EPYC: ``docs/benchmarks.md``). The table
reports the median times and the paired ratios.

``--compare-ref REF`` instead times ``MujocoModel.rollout`` of the library as committed at git
ref ``REF`` (extracted with ``git archive`` and imported as a separate package) against the
working tree's, on the same states and controls, alternating which goes first, and reports the
ratio working tree / REF and the largest cost difference: a check that a change of the model
code does not slow it (default envs then: all supported ones).

    python -m benchmarks.mujoco_rollout [--envs Ant-v5 Humanoid-v5] [--reps 21] [--threads 2]
    python -m benchmarks.mujoco_rollout --compare-ref main [--envs ...] [--reps 15]
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import io
import os
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

import numpy as np
import torch


class _Recorder:
    """Trajectory model that remembers the last controls it evaluated (no copy: a reference)."""

    def __init__(self, model):
        self.model = model
        self.last_U = None

    def rollout(self, state, U):
        self.last_U = U
        return self.model.rollout(state, U)


def _env_step_loop(env, state, U, mujoco) -> np.ndarray:
    """Peers' way: N Python loops of env.step with a state restore before each; returns J (N,)."""
    u = env.unwrapped
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    n, h, _ = U.shape
    J = np.zeros(n)
    for i in range(n):
        mujoco.mj_setState(u.model, u.data, state, spec)
        mujoco.mj_forward(u.model, u.data)
        for k in range(h):
            _, r, term, _, _ = u.step(U[i, k])
            J[i] -= r
            if term:
                break
    return J


def bench_env(
    env_id: str, num_samples: int, horizon: int, reps: int, threads: int, seed: int = 0
) -> dict:
    import mujoco
    from mujoco import rollout as mj_rollout

    import torch_lpmppi as lp
    from torch_lpmppi.models.mujoco import MujocoModel

    model = MujocoModel(env_id, num_threads=threads)
    rec = _Recorder(model)
    ctrl = lp.LPMPPI(
        model=rec,
        nu=model.nu,
        horizon=horizon,
        num_samples=num_samples,
        sigma=0.5,
        cutoff_hz=3.0,
        order=2,
        dt=model.dt,
        temperature=0.5,
        u_min=model.u_low.tolist(),
        u_max=model.u_high.tolist(),
        seed=seed,
    )
    env = model.make_env()
    env.reset(seed=seed)
    for _ in range(10):  # get the robot onto the ground: contacts make the physics representative
        env.step(np.zeros(model.nu))
    state = model.get_state(env)
    state_t = torch.from_numpy(state)[None]

    pool = mj_rollout.Rollout(nthread=0 if threads == 1 else threads)
    datas = [mujoco.MjData(model.mj_model) for _ in range(threads)]
    pool1 = mj_rollout.Rollout(nthread=0)  # single-thread floor: how much the threads can give here
    fs = model.frame_skip
    start = np.ascontiguousarray(np.repeat(state[None], num_samples, axis=0))
    states_out = np.empty((num_samples, horizon * fs, model.nstate))
    models = [model.mj_model] * num_samples

    rep = 0

    def controller():
        ctrl.reset(seed + rep)
        ctrl(state_t)

    def bare():
        pool.rollout(
            models, datas, start, control, skip_checks=True, nstep=horizon * fs, state=states_out
        )

    def bare1():
        pool1.rollout(
            models,
            datas[:1],
            start,
            control,
            skip_checks=True,
            nstep=horizon * fs,
            state=states_out,
        )

    def loop():
        _env_step_loop(env, state, U, mujoco)

    def take_controls():  # untimed: what the controller just simulated, for the floors
        U = rec.last_U[0].detach().to("cpu", torch.float64).numpy()  # (N, H, nu)
        return U, np.ascontiguousarray(np.repeat(U, fs, axis=1))

    entries = {"controller": controller, "bare": bare, "bare1": bare1, "loop": loop}
    times = {k: [] for k in entries}
    # warm-up (allocations, first Batch); its controls feed the first repetition's floors
    controller()
    U, control = take_controls()
    for rep in range(reps):
        # every repetition times all entries back to back, in an order rotated by one each time
        # (each entry runs first, second, ... equally often); the floors simulate the controls of
        # the controller's latest call (the same distribution of controls as its own)
        names = list(entries)
        names = names[rep % len(names) :] + names[: rep % len(names)]
        for name in names:
            t0 = time.perf_counter()
            entries[name]()
            times[name].append(time.perf_counter() - t0)
            if name == "controller":
                U, control = take_controls()
    J_loop = _env_step_loop(env, state, U, mujoco)
    # sanity: the peers' loop and the model compute the same costs
    J_model = model.rollout(state[None], torch.from_numpy(U[None]))[0].numpy()
    err = np.abs(J_model - J_loop).max() / max(1.0, np.abs(J_loop).max())
    pool.close()
    pool1.close()
    model.close()
    env.close()
    med = lambda t: float(np.median(t)) * 1e3  # noqa: E731

    def ratio(a, b):  # paired: the median over repetitions of the ratio within each
        return float(np.median(np.array(times[a]) / np.array(times[b])))

    return {
        "env": env_id,
        "controller_ms": med(times["controller"]),
        "bare_ms": med(times["bare"]),
        "loop_ms": med(times["loop"]),
        "bare1_ms": med(times["bare1"]),
        "ctrl_vs_bare": ratio("controller", "bare"),
        "loop_vs_ctrl": ratio("loop", "controller"),
        "bare1_vs_bare": ratio("bare1", "bare"),
        "J_rel_err": float(err),
        "reps": reps,
    }


def platform_line() -> str:
    """CPU model (``/proc/cpuinfo``), CPU count and date, for the header of a measurement."""
    import datetime
    import platform

    from experiments.platform import cpu_field

    cpu = cpu_field("model name") or platform.processor() or platform.machine()
    return f"{cpu}, {os.cpu_count()} CPUs, {datetime.date.today().isoformat()}"


def load_ref_mujoco(ref: str):
    """``torch_lpmppi.models.mujoco`` as committed at git ref ``ref``, imported as
    ``torch_lpmppi_ref``.

    The ref's ``torch_lpmppi`` folder is extracted into a temporary directory and imported under
    another package name, so that both versions live in one process (its relative imports stay
    inside it).
    """
    root = Path(__file__).resolve().parents[1]
    try:
        tar = subprocess.run(
            ["git", "archive", ref, "torch_lpmppi"], cwd=root, capture_output=True, check=True
        ).stdout
    except subprocess.CalledProcessError as exc:
        raise ValueError(
            f"--compare-ref {ref!r}: git archive failed: {exc.stderr.decode().strip()}"
        ) from exc
    tmp = Path(tempfile.mkdtemp(prefix="lpmppi-ref-"))
    with tarfile.open(fileobj=io.BytesIO(tar)) as t:
        t.extractall(tmp, filter="data")
    spec = importlib.util.spec_from_file_location(
        "torch_lpmppi_ref",
        tmp / "torch_lpmppi" / "__init__.py",
        submodule_search_locations=[str(tmp / "torch_lpmppi")],
    )
    pkg = importlib.util.module_from_spec(spec)
    sys.modules["torch_lpmppi_ref"] = pkg
    spec.loader.exec_module(pkg)
    return importlib.import_module("torch_lpmppi_ref.models.mujoco")


def compare_env(
    env_id: str, ref_mujoco, num_samples: int, horizon: int, reps: int, threads: int, seed: int = 0
) -> dict:
    """Median ``rollout`` wall and CPU times of the ref's and the working tree's ``MujocoModel``,
    interleaved.

    The CPU time (``time.process_time``, all threads of the process) is the steadier figure on a
    loaded machine: other processes lengthen the wall time but not the work done.
    """
    from torch_lpmppi.models.mujoco import MujocoModel

    models = {
        "ref": ref_mujoco.MujocoModel(env_id, num_threads=threads),
        "new": MujocoModel(env_id, num_threads=threads),
    }
    new = models["new"]
    env = new.make_env()
    env.reset(seed=seed)
    for _ in range(10):  # onto the ground, as in bench_env
        env.step(np.zeros(new.nu))
    state = torch.from_numpy(new.get_state(env))[None]
    env.close()
    rng = np.random.default_rng(seed)
    wall = {"ref": [], "new": []}
    cpu = {"ref": [], "new": []}
    err = 0.0
    for rep in range(reps + 1):  # rep 0 warms both up (pools, first Batch) and is not timed
        U = torch.from_numpy(
            rng.uniform(new.u_low, new.u_high, (1, num_samples, horizon, new.nu))
        ).float()
        J = {}
        for name in ("new", "ref") if rep % 2 else ("ref", "new"):
            t0, c0 = time.perf_counter(), time.process_time()
            J[name] = models[name].rollout(state, U)
            if rep:
                wall[name].append(time.perf_counter() - t0)
                cpu[name].append(time.process_time() - c0)
        err = max(err, float((J["new"] - J["ref"]).abs().max()))
    for m in models.values():
        m.close()
    med = lambda t: float(np.median(t)) * 1e3  # noqa: E731
    return {
        "env": env_id,
        "ref_ms": med(wall["ref"]),
        "new_ms": med(wall["new"]),
        "ratio": med(wall["new"]) / med(wall["ref"]),
        "ref_cpu_ms": med(cpu["ref"]),
        "new_cpu_ms": med(cpu["new"]),
        "cpu_ratio": med(cpu["new"]) / med(cpu["ref"]),
        "J_max_diff": err,
    }


def main_compare(a) -> list:
    from torch_lpmppi.models.mujoco import SUPPORTED_ENVS

    ref_mujoco = load_ref_mujoco(a.compare_ref)
    envs = a.envs or list(SUPPORTED_ENVS)
    print(
        f"MujocoModel.rollout, working tree vs {a.compare_ref}: N={a.num_samples}, "
        f"H={a.horizon}, B=1, {a.threads} MuJoCo threads, {a.reps} reps (medians), "
        f"{platform_line()}, load average at start {os.getloadavg()[0]:.1f}"
    )
    rows = [compare_env(e, ref_mujoco, a.num_samples, a.horizon, a.reps, a.threads) for e in envs]
    head = (
        f"{'env':<15} {'ref ms':>9} {'tree ms':>9} {'tree/ref':>9} {'ref cpu ms':>11} "
        f"{'tree cpu ms':>12} {'cpu tree/ref':>13} {'max |dJ|':>9}"
    )
    print(head)
    print("-" * len(head))
    for r in rows:
        print(
            f"{r['env']:<15} {r['ref_ms']:>9.1f} {r['new_ms']:>9.1f} {r['ratio']:>9.3f} "
            f"{r['ref_cpu_ms']:>11.1f} {r['new_cpu_ms']:>12.1f} {r['cpu_ratio']:>13.3f} "
            f"{r['J_max_diff']:>9.1e}"
        )
    print(
        f"ref = git {a.compare_ref}; tree = the working tree; wall and CPU time (all threads) "
        "of one rollout call"
    )
    return rows


def main(argv=None):
    p = argparse.ArgumentParser(
        prog="python -m benchmarks.mujoco_rollout",
        description=__doc__.split("\n")[0],
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument(
        "--envs",
        nargs="+",
        default=None,
        help="Gymnasium MuJoCo env ids (None: Ant-v5 Humanoid-v5; with --compare-ref: "
        "all supported)",
    )
    p.add_argument("--num-samples", type=int, default=100, help="samples N per plan")
    p.add_argument("--horizon", type=int, default=15, help="horizon H")
    p.add_argument(
        "--reps",
        type=int,
        default=21,
        help="timed repetitions (medians of times and of paired ratios)",
    )
    p.add_argument(
        "--threads", type=int, default=os.cpu_count() or 1, help="MuJoCo rollout threads"
    )
    p.add_argument(
        "--compare-ref",
        metavar="REF",
        default=None,
        help="time MujocoModel.rollout of git ref REF against the working tree instead",
    )
    a = p.parse_args(argv)
    torch.set_num_threads(1)
    if a.compare_ref is not None:
        return main_compare(a)
    a.envs = a.envs or ["Ant-v5", "Humanoid-v5"]
    print(
        f"N={a.num_samples}, H={a.horizon}, B=1, {a.threads} MuJoCo threads, {platform_line()}, "
        f"load average at start {os.getloadavg()[0]:.1f} (absolute times vary with the load, "
        "ratios less)"
    )
    rows = [bench_env(e, a.num_samples, a.horizon, a.reps, a.threads) for e in a.envs]
    head = (
        f"{'env':<13} {'controller ms':>14} {'(a) bare ms':>12} {'(b) loop ms':>12} "
        f"{'(a) 1 thr ms':>13} {'ctrl/(a)':>9} {'(b)/ctrl':>9} {'(a)1/(a)':>9} {'J check':>9}"
    )
    print(head)
    print("-" * len(head))
    for r in rows:
        print(
            f"{r['env']:<13} {r['controller_ms']:>14.1f} {r['bare_ms']:>12.1f} "
            f"{r['loop_ms']:>12.1f} {r['bare1_ms']:>13.1f} "
            f"{r['ctrl_vs_bare']:>9.3f} {r['loop_vs_ctrl']:>9.2f} {r['bare1_vs_bare']:>9.2f} "
            f"{r['J_rel_err']:>9.1e}"
        )
    print(
        "ratios: median over repetitions of the ratio within a repetition (paired). (a)1/(a): "
        "speed-up the thread pool gives on this CPU under the current load (bounds what (b)/ctrl "
        "can reach)."
    )
    print(
        "targets: ctrl/(a) <= 1.15, (b)/ctrl >= 2. J check: max |J_model - J_loop| / "
        "max(1, |J_loop|) on the last controls (both start from the restored state's own "
        "kinematics)"
    )
    return rows


if __name__ == "__main__":
    main()
