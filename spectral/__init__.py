"""Policy action spectra of SB3 / rl-zoo3 agents, fitted with white, colored and low-pass noise.

Modules (heavy dependencies -- gymnasium, stable-baselines3, matplotlib -- are imported lazily):

* :mod:`spectral.train`    -- ``python -m spectral.train``: train SAC/TD3/PPO/TQC with rl-zoo3's hyperparameters,
  resumable across sessions.
* :mod:`spectral.policies` -- load an SB3 zip or an rl-zoo3 log folder; evaluate, record and tabulate
  the committed policies; hub download only on request.
* :mod:`spectral.psd`      -- deterministic roll-outs and Welch spectra of the actions.
* :mod:`spectral.fit`      -- ``python -m spectral.fit``: fit ``lp.White/lp.Colored/lp.LowPass`` spectra
  to several agents per env, with verdicts per agent and across agents.

The names below are re-exported lazily (so ``python -m spectral.fit`` does not import the module twice).
"""

import importlib

_EXPORTS = {
    "FAMILIES": "fit", "FitResult": "fit", "fit_all": "fit", "fit_colored": "fit", "fit_lowpass": "fit",
    "fit_white": "fit", "verdicts": "fit", "across_agents": "fit", "HubUnavailableError": "policies", "Policy": "policies", "download_from_hub": "policies",
    "load_policy": "policies", "packaged_policy_path": "policies", "PolicySpectrum": "psd",
    "policy_spectrum": "psd", "rollout_actions": "psd", "welch_psd": "psd",
}
__all__ = sorted(_EXPORTS)


def __getattr__(name):
    if name in _EXPORTS:
        return getattr(importlib.import_module(f".{_EXPORTS[name]}", __name__), name)
    raise AttributeError(f"module 'spectral' has no attribute {name!r}")
