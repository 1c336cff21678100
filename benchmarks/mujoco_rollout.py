"""Planning-step time of MPPI with the MuJoCo model vs the physics floor and the peers' env.step loop.

For each environment (Ant-v5 and Humanoid-v5 by default), N=100 samples, H=15 steps, B=1:

* ``controller``: median wall time of one ``lp.MPPI(model=MujocoModel(...))(state)`` call
  (sampling, clipping, the threaded rollout with exact rewards, the weighted update);
* ``(a) bare rollout``: one ``mujoco.rollout`` call on the same thread pool size, over the same
  controls the controller just evaluated (each repeated frame_skip times), from the same state,
  computing nothing else: the physical floor;
* ``(a) 1 thread``: the same bare rollout on the calling thread only, which shows how much the
  thread pool can give on this machine at this moment (on a shared machine: little);
* ``(b) env.step loop``: what public MPPI code does: for each sample restore the env's full
  physics state (``mj_setState`` + ``mj_forward``, as ``env.set_state`` does) and call
  ``env.step`` H times in Python, summing rewards until termination.

The three are measured interleaved, repetition by repetition, in one run, so that load from
other processes hits them alike; the table reports medians and their ratios.

    python -m benchmarks.mujoco_rollout [--envs Ant-v5 Humanoid-v5] [--reps 7] [--threads 2]
"""

from __future__ import annotations

import argparse
import os
import time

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


def bench_env(env_id: str, num_samples: int, horizon: int, reps: int, threads: int, seed: int = 0) -> dict:
    import mujoco
    from mujoco import rollout as mj_rollout

    import torch_lpmppi as lp
    from torch_lpmppi.models.mujoco import MujocoModel

    model = MujocoModel(env_id, num_threads=threads)
    rec = _Recorder(model)
    ctrl = lp.LPMPPI(model=rec, nu=model.nu, horizon=horizon, num_samples=num_samples, sigma=0.5, cutoff_hz=3.0,
                     order=2, dt=model.dt, temperature=0.5, u_min=model.u_low.tolist(), u_max=model.u_high.tolist(),
                     seed=seed)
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

    t_ctrl, t_bare, t_loop, t_bare1 = [], [], [], []
    ctrl(state_t)  # warm-up (allocations, first Batch)
    for rep in range(reps):
        ctrl.reset(seed + rep)
        t0 = time.perf_counter()
        ctrl(state_t)
        t_ctrl.append(time.perf_counter() - t0)
        U = rec.last_U[0].detach().to("cpu", torch.float64).numpy()  # (N, H, nu), what the controller simulated
        control = np.ascontiguousarray(np.repeat(U, fs, axis=1))
        t0 = time.perf_counter()
        pool.rollout(models, datas, start, control, skip_checks=True, nstep=horizon * fs, state=states_out)
        t_bare.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        pool1.rollout(models, datas[:1], start, control, skip_checks=True, nstep=horizon * fs, state=states_out)
        t_bare1.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        J_loop = _env_step_loop(env, state, U, mujoco)
        t_loop.append(time.perf_counter() - t0)
    # sanity: the peers' loop and the model compute the same costs
    J_model = model.rollout(state[None], torch.from_numpy(U[None]))[0].numpy()
    err = np.abs(J_model - J_loop).max() / max(1.0, np.abs(J_loop).max())
    pool.close()
    pool1.close()
    model.close()
    env.close()
    med = lambda t: float(np.median(t)) * 1e3  # noqa: E731
    return {"env": env_id, "controller_ms": med(t_ctrl), "bare_ms": med(t_bare), "loop_ms": med(t_loop), "bare1_ms": med(t_bare1),
            "J_rel_err": float(err)}


def main(argv=None):
    p = argparse.ArgumentParser(prog="python -m benchmarks.mujoco_rollout", description=__doc__.split("\n")[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--envs", nargs="+", default=["Ant-v5", "Humanoid-v5"], help="Gymnasium MuJoCo env ids")
    p.add_argument("--num-samples", type=int, default=100, help="samples N per plan")
    p.add_argument("--horizon", type=int, default=15, help="horizon H")
    p.add_argument("--reps", type=int, default=7, help="timed repetitions (median reported)")
    p.add_argument("--threads", type=int, default=os.cpu_count() or 1, help="MuJoCo rollout threads")
    a = p.parse_args(argv)
    torch.set_num_threads(1)
    print(f"N={a.num_samples}, H={a.horizon}, B=1, {a.threads} MuJoCo threads, {os.cpu_count()} CPUs, "
          f"load average at start {os.getloadavg()[0]:.1f} (shared machine: absolute times vary, ratios less)")
    rows = [bench_env(e, a.num_samples, a.horizon, a.reps, a.threads) for e in a.envs]
    head = (f"{'env':<13} {'controller ms':>14} {'(a) bare ms':>12} {'(b) loop ms':>12} {'(a) 1 thr ms':>13} "
            f"{'ctrl/(a)':>9} {'(b)/ctrl':>9} {'(a)1/(a)':>9} {'J check':>9}")
    print(head)
    print("-" * len(head))
    for r in rows:
        print(f"{r['env']:<13} {r['controller_ms']:>14.1f} {r['bare_ms']:>12.1f} {r['loop_ms']:>12.1f} {r['bare1_ms']:>13.1f} "
              f"{r['controller_ms'] / r['bare_ms']:>9.3f} {r['loop_ms'] / r['controller_ms']:>9.2f} "
              f"{r['bare1_ms'] / r['bare_ms']:>9.2f} "
              f"{r['J_rel_err']:>9.1e}")
    print("(a)1/(a): speed-up the thread pool gives on this machine right now (bounds what (b)/ctrl can reach).")
    print("targets: ctrl/(a) <= 1.15, (b)/ctrl >= 2. J check: max |J_model - J_loop| / max(1, |J_loop|) "
          "on the last controls (both start from the restored state's own kinematics)")
    return rows


if __name__ == "__main__":
    main()
