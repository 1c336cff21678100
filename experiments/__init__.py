"""Experiments of the LP-MPPI paper on top of :mod:`torch_lpmppi`.

- :mod:`experiments.tasks`: problem definitions (torch pendulum, racing car and track, Panda arm,
  Gymnasium MuJoCo envs) and their registry;
- :mod:`experiments.studies`: what is run over them (gym, smoothness, overhead, ...), one
  protocol (config, plan, collect, render) and a registry;
- :mod:`experiments.engine`: tuning and grid evaluation as Optuna studies on a shared storage;
- :mod:`experiments.episode`: the one closed-loop episode runner;
- :mod:`experiments.methods`: the compared planners and their parameter ranges;
- :mod:`experiments.runner`, :mod:`experiments.report`, :mod:`experiments.cli`: run, render,
  command line.

Run ``python -m experiments --help``.
"""
