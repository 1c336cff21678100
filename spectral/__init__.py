"""Policy action spectra of SB3 / rl-zoo3 agents, fitted with white, colored and low-pass noise.

Modules (heavy dependencies -- gymnasium, stable-baselines3, matplotlib -- are imported lazily):

* :mod:`spectral.train`    -- ``python -m spectral.train``: train SAC/TD3/PPO/TQC with rl-zoo3's
  hyperparameters, resumable.
* :mod:`spectral.policies` -- load an SB3 zip or an rl-zoo3 log folder; evaluate, record and
  tabulate the committed policies; hub download only on request.
* :mod:`spectral.psd`      -- deterministic roll-outs and Welch spectra of the actions.
* :mod:`spectral.families` -- fit ``lp.White/lp.Colored/lp.LowPass`` spectra to one spectrum under
  the log or linear norm; the bootstrap of a verdict over episodes.
* :mod:`spectral.report`   -- the fit's tidy rows, verdicts per agent and across agents, figure and
  Markdown section.
* :mod:`spectral.fit`      -- ``python -m spectral.fit``: roll out several agents per env, fit and
  write every output.
* :mod:`spectral.records`, :mod:`spectral.curves` -- the policy records, their Markdown tables and
  the learning curves.

The names below are re-exported lazily (so ``python -m spectral.fit`` does not import the module
twice).
"""

import importlib

_EXPORTS = {
    "FAMILIES": "families",
    "FitResult": "families",
    "fit_all": "families",
    "fit_colored": "families",
    "fit_lowpass": "families",
    "fit_white": "families",
    "verdicts": "report",
    "across_agents": "report",
    "HubUnavailableError": "policies",
    "Policy": "policies",
    "download_from_hub": "policies",
    "load_policy": "policies",
    "packaged_policy_path": "policies",
    "PolicySpectrum": "psd",
    "policy_spectrum": "psd",
    "rollout_actions": "psd",
    "welch_psd": "psd",
}
__all__ = sorted(_EXPORTS)


def __getattr__(name):
    if name in _EXPORTS:
        return getattr(importlib.import_module(f".{_EXPORTS[name]}", __name__), name)
    raise AttributeError(f"module 'spectral' has no attribute {name!r}")
