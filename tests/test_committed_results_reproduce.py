"""Committed study results reproduce from their recorded parameters with today's code.

A regression guard for changes below the studies (controller defaults, samplers, the MuJoCo
model, the episode runner): one episode per (env, method) of ``docs/results/gym/results.csv``,
rebuilt from the row's own parameters, must give the committed return. (It caught the library's
``shift_fill`` default moving from "repeat" to "zero": the studies pin
``experiments.methods.STUDY_SHIFT_FILL``.)

Bit-exact reproduction holds on the platform that ran the episode only (``experiments.platform``:
on an AMD AVX2 machine, 4 of these 6 Intel AVX-512 episodes differ, and MuJoCo 4.1.0 changes a
fifth), so a row recorded on another platform is skipped with the difference named;
``python -m experiments replay --rows all --update`` re-evaluates a folder on a new platform.
"""

import json
from pathlib import Path

import pytest

pytest.importorskip("gymnasium")
pytest.importorskip("mujoco")
pd = pytest.importorskip("pandas")

from experiments.episode import run_episode  # noqa: E402
from experiments.platform import platform_key  # noqa: E402
from experiments.replay import row_platform  # noqa: E402
from experiments.studies.base import controller_for  # noqa: E402
from experiments.tasks import make_task  # noqa: E402

RESULTS = Path(__file__).resolve().parents[1] / "docs" / "results" / "gym" / "results.csv"
ROWS = pd.read_csv(RESULTS) if RESULTS.is_file() else None
CASES = [] if ROWS is None else [
    (env, method) for env in ("HalfCheetah-v5", "Hopper-v5") for method in ("MPPI", "LP-MPPI", "SMPPI")]


@pytest.mark.parametrize("env,method", CASES)
def test_gym_cell_reproduces_committed_return(env, method):
    rows = ROWS[(ROWS.env == env) & (ROWS.method == method) & (ROWS.horizon == 5) & (ROWS.num_samples == 10)]
    row = rows[rows.seed == rows.seed.min()].iloc[0]
    if row_platform(row) != platform_key():
        pytest.skip(f"committed on {row_platform(row)!r}, this machine is {platform_key()!r}: "
                    "last bits (and chaotic episodes) differ across platforms")
    task = make_task(env, mujoco_threads=1)
    try:
        ctrl = controller_for(task, method, json.loads(row["params"]), int(row.horizon), int(row.num_samples),
                              int(row.seed))
        ep = run_episode(task, ctrl, int(row.steps), int(row.seed))
    finally:
        task.close()
    assert ep.steps == int(row.steps)
    assert ep.total_return == pytest.approx(float(row["return"]), rel=1e-9, abs=1e-9)
