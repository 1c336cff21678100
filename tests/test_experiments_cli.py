"""Command lines derived from the config dataclasses: every field an option, its docstring the
help, its default shown; one checker for every field's type and range."""

import re
from typing import Annotated

import pytest

pytest.importorskip("optuna")

from experiments.cli import main, parser  # noqa: E402
from experiments.config import Range, Unique, check_value, field_docs  # noqa: E402
from experiments.studies import STUDIES  # noqa: E402


def _help(argv, capsys):
    with pytest.raises(SystemExit):
        parser().parse_args(argv)
    return capsys.readouterr().out


def _options(text):
    """{option: its help text} of an argparse help page."""
    out, current = {}, None
    for line in text.splitlines():
        m = re.match(r"^  (--[a-z-]+)", line)
        if m:
            current = m.group(1)
            out[current] = line
        elif current and line.startswith("    "):
            out[current] += " " + line.strip()
        else:
            current = None
    return out


@pytest.mark.parametrize("study", list(STUDIES))
def test_every_field_is_an_option_with_its_docstring_and_default(study, capsys):
    cfg_cls = STUDIES[study].Config
    opts = _options(_help(["run", study, "--help"], capsys))
    docs = field_docs(cfg_cls)
    for name in cfg_cls.field_names():
        if name in ("envs", "methods"):
            continue  # --env / --method
        flag = "--" + name.replace("_", "-")
        assert flag in opts, flag
        words = " ".join(docs[name].split()[:4])
        assert words in " ".join(opts[flag].split()), (flag, words)
    for flag, text in opts.items():
        if flag != "--help":
            assert "default" in text, f"{study} {flag} does not show its default: {text}"


def test_derived_options_parse_to_config_values(tmp_path):
    args = parser().parse_args(
        [
            "run",
            "gym",
            "--horizons",
            "5",
            "10",
            "--episode-steps",
            "none",
            "--tune-temperature",
            "--fixed-params",
            '{"MPPI": {"sigma": 0.5}}',
        ]
    )
    assert args.horizons == [5, 10] and args.episode_steps is None and args.tune_temperature is True
    assert args.fixed_params == {"MPPI": {"sigma": 0.5}}
    assert not hasattr(args, "tune_trials")  # not given: the preset's value stays


@pytest.mark.parametrize(
    "argv, match",
    [
        (["run", "gym", "--tune-trials", "0"], "tune_trials must be an integer >= 1, got 0"),
        (["run", "gym", "--horizons", "5", "5"], "horizons has duplicates"),
        (["run", "gym", "--eval-seeds", "2.5"], "eval_seeds must be an integer >= 1, got 2.5"),
        (["run", "racing", "--duration-s", "0"], "duration_s must be a finite number > 0"),
        (["run", "overhead", "--workers", "2"], "workers must be <= 1"),
        (["run", "arm", "--steps", "2"], "steps must be an integer >= 3"),
    ],
)
def test_bad_values_exit_2_before_anything_is_written(tmp_path, capsys, argv, match):
    out = tmp_path / "out"
    assert main(argv + ["--out", str(out), "--no-progress"]) == 2
    assert match in capsys.readouterr().err
    assert not out.exists()


def test_check_value():
    pos_ints = Annotated[tuple[int, ...], Range(1), Unique()]
    assert check_value("n", [3.0, 4], pos_ints) == (3, 4)
    for bad, msg in [
        ([0], "n must be integers >= 1, got 0 in [0]"),
        ([], "non-empty list"),
        ("12", "non-empty list"),
        ([1, 1], "duplicates"),
        ([True], "integers"),
    ]:
        with pytest.raises(ValueError, match=re.escape(msg)):
            check_value("n", bad, pos_ints)
    assert check_value("x", None, Annotated[int, Range(1)] | None) is None
    with pytest.raises(ValueError, match=r"x must be a finite number in \[0, 1\], got nan"):
        check_value("x", float("nan"), Annotated[float, Range(0, 1)])
    with pytest.raises(ValueError, match="flag must be true or false"):
        check_value("flag", 1, bool)
