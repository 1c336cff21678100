"""Packaging: one version source, the wheel's contents, and the console commands in a fresh venv."""

import pathlib
import re
import subprocess
import sys
import tomllib
import venv
import zipfile

import pytest

import torch_lpmppi
import torch_lpmppi_lab

ROOT = pathlib.Path(__file__).resolve().parents[1]
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())


def test_one_version_source_and_license_files():
    assert "version" not in PYPROJECT["project"] and "version" in PYPROJECT["project"]["dynamic"]
    assert PYPROJECT["tool"]["setuptools"]["dynamic"]["version"] == {"attr": "torch_lpmppi.__version__"}
    cff = (ROOT / "CITATION.cff").read_text()
    assert re.search(r'^version: "?([^"\n]+)"?$', cff, re.M).group(1) == torch_lpmppi.__version__
    assert "preferred-citation:" in cff and "LP-MPPI: Low-Pass Filtering" in cff
    assert PYPROJECT["project"]["license"] == "MIT" and (ROOT / "LICENSE").read_text().startswith("MIT License")
    assert (ROOT / "CHANGELOG.md").is_file() and (ROOT / "torch_lpmppi" / "py.typed").is_file()


def test_every_package_folder_is_listed_for_the_wheel():
    """The explicit package list (needed for the torch_lpmppi_lab mapping) misses no sub-package."""
    tool = PYPROJECT["tool"]["setuptools"]
    listed = set(tool["packages"])
    dirs = {v: k for k, v in tool["package-dir"].items()}
    for folder, prefix in [("torch_lpmppi", "torch_lpmppi"), *dirs.items()]:
        for init in (ROOT / folder).rglob("__init__.py"):
            rel = init.parent.relative_to(ROOT / folder).parts
            assert ".".join((prefix, *rel)) in listed, f"{init.parent} is not in [tool.setuptools] packages"


def test_console_scripts_name_the_launcher_commands():
    scripts = PYPROJECT["project"]["scripts"]
    assert set(scripts) == set(torch_lpmppi_lab.COMMANDS)
    for name, target in scripts.items():
        module, func = target.split(":")
        assert module == "torch_lpmppi_lab" and callable(getattr(torch_lpmppi_lab, func)), name


def test_wheel_holds_the_library_and_the_launcher_only_and_its_commands_run(tmp_path):
    """``pip install .`` into a fresh venv: no top-level ``experiments``/``spectral``, no policy zips,
    and the console commands run outside the checkout."""
    pip = [sys.executable, "-m", "pip"]
    build = subprocess.run([*pip, "wheel", "--no-deps", "--no-build-isolation", "-q", "-w", str(tmp_path), str(ROOT)],
                           capture_output=True, text=True, timeout=300)
    assert build.returncode == 0, build.stderr
    wheel = next(tmp_path.glob("torch_lpmppi-*.whl"))
    names = zipfile.ZipFile(wheel).namelist()
    tops = {n.split("/")[0] for n in names if not n.split("/")[0].endswith(".dist-info")}
    assert tops == {"torch_lpmppi", "torch_lpmppi_lab"}
    assert "torch_lpmppi/py.typed" in names and "torch_lpmppi/models/assets/panda_arm.urdf" in names
    assert "torch_lpmppi_lab/experiments/cli.py" in names and "torch_lpmppi_lab/spectral/fit.py" in names
    assert not [n for n in names if n.endswith(".zip")]

    env = tmp_path / "venv"
    venv.create(env, with_pip=False)
    site = next(env.glob("lib/python*/site-packages"))
    # dependencies come from this interpreter's site-packages, after the fresh venv's own
    deps = [p for p in sys.path if p.endswith("site-packages")]
    (site / "zz_deps.pth").write_text("\n".join(deps) + "\n")
    py = env / "bin" / "python"
    inst = subprocess.run([*pip, "--python", str(py), "install", "--no-deps", "-q", str(wheel)],
                          capture_output=True, text=True, timeout=300)
    assert inst.returncode == 0, inst.stderr
    outside = tmp_path / "elsewhere"
    outside.mkdir()
    probe = subprocess.run([str(py), "-c", "import torch_lpmppi, importlib.util as u; print(torch_lpmppi.__file__); "
                            "print(u.find_spec('experiments'))"], cwd=outside, capture_output=True, text=True)
    assert probe.returncode == 0, probe.stderr
    assert probe.stdout.split()[0].startswith(str(site)) and probe.stdout.split()[1] == "None"
    for name in torch_lpmppi_lab.COMMANDS:
        out = subprocess.run([str(env / "bin" / name), "--help"], cwd=outside, capture_output=True, text=True,
                             timeout=120)
        assert out.returncode == 0 and out.stdout.startswith("usage:"), (name, out.stderr[-2000:])
