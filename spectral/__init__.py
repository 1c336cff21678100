"""Policy action spectra of SB3 / rl-zoo3 agents, fitted with white, colored and low-pass noise."""
