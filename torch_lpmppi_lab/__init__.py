"""Console commands for the studies, the policy-spectrum tools and the benchmarks.

The repository keeps the research code in the top-level folders ``experiments/``, ``spectral/``
and ``benchmarks/`` (run them from a checkout: ``python -m experiments ...``). Those names are
taken on the package index, so the wheel does not install them as top-level packages: it ships
them inside this package (``torch_lpmppi_lab/experiments``, ...; the policy zips stay in the
repository) and puts that folder on ``sys.path`` only in the processes these commands start.
``import experiments`` in your own interpreter therefore never picks up this copy.

Commands (``[project.scripts]`` in ``pyproject.toml``)::

    lpmppi-demo        = python -m experiments.demo
    lpmppi-experiments = python -m experiments            (run STUDY | report | list)
    lpmppi-spectral    = python -m spectral.fit
    lpmppi-train       = python -m spectral.train
    lpmppi-policies    = python -m spectral.policies
"""

from __future__ import annotations

import importlib
import importlib.util
import os
import sys

__all__ = ["COMMANDS", "research_root", "run"]

#: console command -> ``module:function`` of the research code it runs.
COMMANDS = {
    "lpmppi-demo": "experiments.demo:main",
    "lpmppi-experiments": "experiments.cli:main",
    "lpmppi-spectral": "spectral.fit:main",
    "lpmppi-train": "spectral.train:main",
    "lpmppi-policies": "spectral.policies:main",
}


def research_root() -> str:
    """Folder that holds ``experiments/`` and ``spectral/``: this package's folder in a wheel,
    the repository root in a checkout or an editable install."""
    spec = importlib.util.find_spec(__name__ + ".experiments")
    if spec is not None and spec.submodule_search_locations:
        return os.path.dirname(os.path.abspath(list(spec.submodule_search_locations)[0]))
    return os.path.dirname(os.path.dirname(os.path.abspath(__file__)))  # checkout without install


def run(target: str, argv: list[str] | None = None) -> int:
    """Import ``module:function`` from the research code and call it with ``argv``.

    Returns the function's exit status (a function that returns something other than an int,
    such as the demo's result rows, counts as success).
    """
    root = research_root()
    if root not in sys.path:
        sys.path.insert(0, root)  # also inherited by spawned worker processes
    module, _, func = target.partition(":")
    rc = getattr(importlib.import_module(module), func)(argv)
    return rc if isinstance(rc, int) else 0


def _command(name: str):
    def entry() -> None:
        sys.exit(run(COMMANDS[name]))

    entry.__name__ = entry.__qualname__ = name.replace("-", "_")
    return entry


demo_command = _command("lpmppi-demo")
experiments_command = _command("lpmppi-experiments")
spectral_command = _command("lpmppi-spectral")
train_command = _command("lpmppi-train")
policies_command = _command("lpmppi-policies")
