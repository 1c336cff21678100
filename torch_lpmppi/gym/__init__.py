"""Plan in Gymnasium environments: an agent, episodes with smoothness metrics, and a CLI.

* :class:`Agent`: any controller and sampler of the library acting in an env,
  ``agent.act(obs) -> action``; :meth:`Agent.from_env` builds it in one line, with the env's own
  exact model (:class:`~torch_lpmppi.models.mujoco.MujocoModel`) for the supported MuJoCo envs
  or a user model (a torch ``nn.Module``, a trajectory model, dynamics and cost) for any env.
* :func:`run_episode`, :func:`run_episodes`: closed-loop episodes (single or vector env, with a
  per-row plan reset at autoreset), returning :class:`Episode` records (returns, controls, MSSD
  and MSGFD).
* ``python -m torch_lpmppi.gym ENV --planner lpmppi``: one episode with a progress bar, a plot
  of the controls and rewards, and a video where a renderer is available.

Importing this package needs neither gymnasium nor mujoco; making an agent for a MuJoCo env does.

>>> import gymnasium as gym, torch_lpmppi as lp
>>> env = gym.make("Swimmer-v5")
>>> agent = lp.gym.Agent.from_env(env, "lpmppi", horizon=10, num_samples=16, cutoff_hz=3.0,
...                               seed=0, num_threads=1)
>>> obs, _ = env.reset(seed=0)
>>> action = agent.act(obs)
>>> action.shape, bool(env.action_space.contains(action.astype("float32")))
((2,), True)
>>> agent.close(); env.close()
"""

from .agent import PLANNERS, Agent, check_wrappers
from .episodes import Episode, run_episode, run_episodes, smoothness

__all__ = [
    "Agent",
    "PLANNERS",
    "check_wrappers",
    "Episode",
    "run_episode",
    "run_episodes",
    "smoothness",
]
