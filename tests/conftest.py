"""Test tiers (see ``[tool.pytest.ini_options]`` in pyproject.toml): ``pytest`` runs the tests not
marked ``slow``; ``pytest -m slow`` the others; ``.ci/run`` both.

At the end of a run this names the tests outside the slow tier that took longer than
:data:`SLOW_SECONDS` (setup and call together), so a heavy new test gets its ``@pytest.mark.slow``.
"""

import os

#: A test that takes longer than this (seconds, on 2 cores) belongs in the slow tier.
SLOW_SECONDS = float(os.environ.get("LPMPPI_SLOW_SECONDS", "15"))

_durations: dict[str, float] = {}


def pytest_runtest_logreport(report):
    if report.when in ("setup", "call") and "slow" not in report.keywords:
        _durations[report.nodeid] = _durations.get(report.nodeid, 0.0) + report.duration


def pytest_terminal_summary(terminalreporter, exitstatus, config):
    heavy = sorted(((d, n) for n, d in _durations.items() if d > SLOW_SECONDS), reverse=True)
    if heavy:
        terminalreporter.write_sep(
            "-",
            f"tests over {SLOW_SECONDS:g} s outside the slow tier (mark them @pytest.mark.slow)",
        )
        for d, n in heavy:
            terminalreporter.write_line(f"{d:7.1f} s  {n}")
