"""Policy action spectra of SB3 / rl-zoo3 agents, fitted with white, colored and low-pass noise.

Modules (heavy dependencies -- gymnasium, stable-baselines3, matplotlib -- are imported lazily):

* :mod:`spectral.train`    -- ``python -m spectral.train``: train SAC/TD3/PPO with rl-zoo3's hyperparameters.
* :mod:`spectral.policies` -- load an SB3 zip or an rl-zoo3 log folder; hub download only on request.
* :mod:`spectral.psd`      -- deterministic roll-outs and Welch spectra of the actions.
* :mod:`spectral.fit`      -- ``python -m spectral.fit``: fit ``lp.White/lp.Colored/lp.LowPass`` spectra.
"""

from .fit import FAMILIES, FitResult, fit_all, fit_colored, fit_lowpass, fit_white
from .policies import HubUnavailableError, Policy, download_from_hub, load_policy, packaged_policy_path
from .psd import PolicySpectrum, policy_spectrum, rollout_actions, welch_psd

__all__ = [
    "FAMILIES", "FitResult", "fit_all", "fit_colored", "fit_lowpass", "fit_white",
    "HubUnavailableError", "Policy", "download_from_hub", "load_policy", "packaged_policy_path",
    "PolicySpectrum", "policy_spectrum", "rollout_actions", "welch_psd",
]
