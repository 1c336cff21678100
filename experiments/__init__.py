"""Experiments of the LP-MPPI paper: method registry, studies (gym, smoothness, overhead), an
Optuna-backed engine for tuning and grid evaluation on a shared storage, and reports.

Run ``python -m experiments --help``.
"""
