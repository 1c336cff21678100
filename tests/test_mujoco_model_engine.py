"""The shared MuJoCo rollout engine against plain ``mj_step`` loops, and its invalid steps."""

import numpy as np
import pytest
import torch

mujoco = pytest.importorskip("mujoco")

from torch_lpmppi.models.mujoco.engine import RolloutEngine, trajectory_costs  # noqa: E402

# a box on a slide and a hinge, resting on the floor: contacts, a limited and an unlimited motor,
# and sensors
XML = """
<mujoco>
  <option timestep="0.005"/>
  <worldbody>
    <geom type="plane" size="5 5 .1"/>
    <body pos="0 0 .099">
      <joint name="slide" type="slide" axis="1 0 0"/>
      <joint name="hinge" type="hinge" axis="0 1 0"/>
      <geom type="box" size=".1 .1 .1" mass="1"/>
      <site name="tip" pos=".1 0 0"/>
    </body>
  </worldbody>
  <actuator>
    <motor name="push" joint="slide" ctrlrange="-1 1"/>
    <motor name="twist" joint="hinge"/>
  </actuator>
  <sensor>
    <framepos objtype="site" objname="tip"/>
    <actuatorfrc actuator="push"/>
  </sensor>
</mujoco>
"""
SPEC = mujoco.mjtState.mjSTATE_FULLPHYSICS


@pytest.fixture(scope="module")
def engine():
    e = RolloutEngine(mujoco.MjModel.from_xml_string(XML), num_threads=2)
    yield e
    e.close()


def _start(engine, b, time=0.3):
    """``b`` start states after a short settle, at ``time``."""
    m, d = engine.mj_model, mujoco.MjData(engine.mj_model)
    out = []
    for j in range(b):
        mujoco.mj_resetData(m, d)
        d.qvel[:] = (0.1 * j, -0.2)
        for _ in range(20):
            mujoco.mj_step(m, d)
        d.time = time
        s = np.empty(engine.nstate)
        mujoco.mj_getState(m, d, s, SPEC)
        out.append(s)
    return np.stack(out)


def _loop(engine, s0, control, substeps):
    """States after each step, each substep's sensors and the derived ``xpos``/``cfrc_ext`` of
    each step, by ``mj_step`` on one ``MjData`` per sample."""
    m, d = engine.mj_model, mujoco.MjData(engine.mj_model)
    n = control.shape[0] // s0.shape[0]
    ends, sens, xpos, cfrc = [], [], [], []
    for i, seq in enumerate(control):
        mujoco.mj_resetData(m, d)
        mujoco.mj_setState(m, d, s0[i // n], SPEC)
        e_i, s_i, x_i, c_i = [], [], [], []
        for c in seq:
            d.ctrl[:] = c
            for _ in range(substeps):
                mujoco.mj_step(m, d)
                s_i.append(d.sensordata.copy())
            mujoco.mj_rnePostConstraint(m, d)
            s = np.empty(engine.nstate)
            mujoco.mj_getState(m, d, s, SPEC)
            e_i.append(s)
            x_i.append(d.xpos.copy())
            c_i.append(d.cfrc_ext.copy())
        ends.append(e_i), sens.append(s_i), xpos.append(x_i), cfrc.append(c_i)
    return np.array(ends), np.array(sens), np.array(xpos), np.array(cfrc)


def _controls(m_rows, h, seed=0):
    return np.random.default_rng(seed).uniform(-1, 1, (m_rows, h, 2))


def test_simulate_equals_an_mj_step_loop(engine):
    s0, control = _start(engine, 2), _controls(6, 7)  # B=2 start states, N=3 each
    ends, sens, _, _ = _loop(engine, s0, control, 3)
    sim = engine.simulate(s0, control, substeps=3, sensordata=True)
    np.testing.assert_array_equal(sim.ends, ends)
    np.testing.assert_array_equal(sim.sensordata, sens)
    assert sim.real.all() and sim.derived == {}


def test_derived_fields_are_those_the_last_mj_step_left(engine):
    s0, control = _start(engine, 2), _controls(4, 5, seed=1)
    ends, _, xpos, cfrc = _loop(engine, s0, control, 3)
    sim = engine.simulate(s0, control, substeps=3, derived=("xpos", "cfrc_ext"))
    np.testing.assert_allclose(sim.ends, ends, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(sim.derived["xpos"], xpos, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(sim.derived["cfrc_ext"], cfrc, rtol=1e-10, atol=1e-10)
    assert np.abs(cfrc).max() > 1.0  # the box rests on the floor: contact forces are compared
    assert sim.real.all()


@pytest.mark.parametrize("substeps", [1, 3])
@pytest.mark.parametrize("derived", [(), ("xpos",)])
@pytest.mark.parametrize(
    "value, actuator, valid",
    [
        (np.nan, 0, False),
        (np.inf, 1, False),
        (1e11, 1, False),  # beyond mjMAXVAL on the unlimited motor: MuJoCo zeroes it
        (1e30, 0, True),  # the limited motor clamps first: a valid (exact) step
        (1e3, 1, True),
    ],
)
def test_a_rejected_control_invalidates_its_step_and_the_rest(
    engine, substeps, derived, value, actuator, valid
):
    s0, control = _start(engine, 1), _controls(3, 5, seed=2)
    for i, k in enumerate((0, 2, 4)):  # first, middle and last step
        control[i, k, actuator] = value
    sim = engine.simulate(s0, control, substeps=substeps, derived=derived)
    ok = engine.valid_steps(sim.real, np.array([False]), 3)
    for i, k in enumerate((0, 2, 4)):
        assert ok[i, :k].all(), (i, k)
        assert (ok[i, k:] == valid).all(), (value, substeps, derived, i, k, ok[i])


@pytest.mark.parametrize("derived", [(), ("xpos",)])
def test_a_simulation_mujoco_resets_is_invalid_from_its_first_step(engine, derived):
    s0 = _start(engine, 2)
    s0[0, engine.qvel0 + 1] = 1e11  # MuJoCo resets the simulation at the first substep
    sim = engine.simulate(s0, _controls(2, 4), substeps=2, derived=derived)
    ok = engine.valid_steps(sim.real, np.array([False, False]), 1)
    assert not ok[0].any() and ok[1].all()


def test_non_finite_start_states_and_their_stand_in(engine):
    s0 = _start(engine, 3)
    s0[1, engine.qpos0] = np.nan
    warm = np.r_[np.zeros((2, 2)), [[np.inf, 0]]]
    x = engine.inputs(s0, torch.zeros(3, 2, 4, 2), nu=2, warmstart=warm)
    np.testing.assert_array_equal(x.bad, [False, True, True])
    np.testing.assert_array_equal(x.state[1], engine.default_state)
    assert np.isfinite(x.warmstart).all()
    sim = engine.simulate(x.state, np.zeros((6, 4, 2)), warmstart=x.warmstart)
    ok = engine.valid_steps(sim.real, x.bad, 2)
    assert ok[:2].all() and not ok[2:].any()


def test_outputs_follow_U_device_and_dtype(engine):
    s0 = _start(engine, 1)
    shape = (1, 2, 3, 2)
    for U, dtype in [
        (torch.zeros(shape), torch.float32),
        (torch.zeros(shape, dtype=torch.float64), torch.float64),
        (np.zeros(shape), torch.float64),
        (torch.zeros(shape, dtype=torch.int64), torch.float64),
    ]:
        x = engine.inputs(s0, U, nu=2)
        out = engine.output(np.ones((1, 2)), x)
        assert out.dtype == dtype and out.device.type == "cpu"
        assert engine.output(np.ones((1, 2), dtype=bool), x).dtype == torch.bool


def test_bad_shapes_empty_batches_and_close():
    e = RolloutEngine(mujoco.MjModel.from_xml_string(XML), num_threads=1)
    s0 = _start(e, 2)
    with pytest.raises(ValueError, match="U must have shape"):
        e.inputs(s0, torch.zeros(2, 3, 4, 3), nu=2)
    with pytest.raises(ValueError, match="state must have shape"):
        e.inputs(s0[:1], torch.zeros(2, 3, 4, 2), nu=2)
    with pytest.raises(ValueError, match="warmstart must have shape"):
        e.inputs(s0, torch.zeros(2, 3, 4, 2), nu=2, warmstart=np.zeros((2, 5)))
    with pytest.raises(ValueError, match="control must have shape"):
        e.simulate(s0, np.zeros((5, 4, 2)))  # 5 rows are not N per each of 2 start states
    with pytest.raises(ValueError, match="substeps"):
        e.simulate(s0, np.zeros((2, 4, 2)), substeps=0)
    for rows, h in [(0, 4), (2, 0)]:
        sim = e.simulate(s0[: rows and 2], np.zeros((rows, h, 2)), substeps=2, sensordata=True)
        assert sim.ends.shape == (rows, h, e.nstate) and sim.real.shape == (rows, h)
        assert sim.sensordata.shape == (rows, 2 * h, e.mj_model.nsensordata)
    e.close()
    e.close()
    with pytest.raises(RuntimeError, match="closed"):
        e.simulate(s0, np.zeros((2, 4, 2)))
    with pytest.raises(RuntimeError, match="closed"):
        e.inputs(s0, torch.zeros(2, 1, 4, 2), nu=2)


def test_trajectory_costs_sum_and_cut_after_termination():
    r = np.array([[1.0, 2.0, 4.0, 8.0], [1.0, 2.0, np.nan, 8.0]])
    np.testing.assert_array_equal(trajectory_costs(r[:1]), [-15.0])
    done = np.array([[False, True, False, True], [True, False, False, False]])
    # the NaN after the end does not count
    np.testing.assert_array_equal(trajectory_costs(r, done), [-3.0, -1.0])
    assert np.isnan(trajectory_costs(r[1:]))[0]
