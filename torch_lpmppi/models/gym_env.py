"""Make Gymnasium environments without the upstream MuJoCo compiler noise.

This module imports neither the planner's models nor (until :func:`gym_make` is called)
gymnasium or mujoco, so that code which only needs environments (``spectral``, scripts) can use
it without the MuJoCo trajectory model of :mod:`torch_lpmppi.models.mujoco`.
"""

from __future__ import annotations

import warnings

__all__ = ["gym_make"]

#: MuJoCo compiler warnings that Gymnasium's own model files raise with MuJoCo >= 4 and that a
#: user can do nothing about; they are dropped instead of printed at every ``gymnasium.make``.
_UPSTREAM_COMPILER_WARNINGS = ("compiler attribute 'settotalmass' is deprecated",)


def _forward_mujoco_warning(message: str) -> None:
    """MuJoCo warning handler installed while :func:`gym_make` makes an environment.

    Parameters
    ----------
    message : str
        MuJoCo's warning text. Messages in :data:`_UPSTREAM_COMPILER_WARNINGS` are dropped;
        any other becomes a Python ``RuntimeWarning`` ``"MuJoCo: <message>"``.
    """
    if not any(message.startswith(w) for w in _UPSTREAM_COMPILER_WARNINGS):
        warnings.warn(f"MuJoCo: {message}", RuntimeWarning, stacklevel=2)


def gym_make(env_id: str, **kwargs):
    """``gymnasium.make(env_id, **kwargs)`` without the upstream MuJoCo deprecation noise.

    With MuJoCo >= 4, compiling Gymnasium's ``half_cheetah.xml`` prints a ``settotalmass``
    deprecation warning (and writes ``MUJOCO_LOG.TXT``) each time an environment is made. While
    the environment is made, MuJoCo's warnings go through a handler that drops that message and
    turns every other one into a Python ``RuntimeWarning``; the previous handler is restored.

    Parameters
    ----------
    env_id : str
        A registered Gymnasium id (MuJoCo or not: without mujoco installed this is plain
        ``gymnasium.make``).
    **kwargs
        Passed to ``gymnasium.make``.

    Returns
    -------
    gymnasium.Env
        The environment, wrapped as ``gymnasium.make`` wraps it.
    """
    import gymnasium as gym

    try:
        import mujoco
    except ImportError:  # not a MuJoCo environment then; gymnasium says so if it is one
        return gym.make(env_id, **kwargs)
    previous = mujoco.get_mju_user_warning()
    mujoco.set_mju_user_warning(_forward_mujoco_warning)
    try:
        return gym.make(env_id, **kwargs)
    finally:
        mujoco.set_mju_user_warning(previous)
