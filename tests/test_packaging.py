"""Packaging: one version source, and the built wheel in a fresh venv that sees only its declared
dependencies (no network: the dependencies are the ones already installed beside this
interpreter, exposed one distribution at a time)."""

import importlib.metadata as md
import pathlib
import re
import subprocess
import sys
import tomllib
import venv
import zipfile

import pytest

import torch_lpmppi

ROOT = pathlib.Path(__file__).resolve().parents[1]
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())


def test_one_version_source_and_license_files():
    assert "version" not in PYPROJECT["project"] and "version" in PYPROJECT["project"]["dynamic"]
    assert PYPROJECT["tool"]["setuptools"]["dynamic"]["version"] == {
        "attr": "torch_lpmppi.__version__"
    }
    cff = (ROOT / "CITATION.cff").read_text()
    assert re.search(r'^version: "?([^"\n]+)"?$', cff, re.M).group(1) == torch_lpmppi.__version__
    assert "preferred-citation:" in cff and "LP-MPPI: Low-Pass Filtering" in cff
    assert PYPROJECT["project"]["license"] == "MIT" and (ROOT / "LICENSE").read_text().startswith(
        "MIT License"
    )
    assert (ROOT / "CHANGELOG.md").is_file() and (ROOT / "torch_lpmppi" / "py.typed").is_file()


def test_the_library_depends_on_nothing_research_only():
    """torch, numpy and scipy; the research code's packages (progress bars, Optuna, ...) are extras,
    and no module of the library imports the research code."""
    names = {re.split(r"[<>=!~;\[ ]", r)[0].lower() for r in PYPROJECT["project"]["dependencies"]}
    assert names == {"torch", "numpy", "scipy"}
    assert "scripts" not in PYPROJECT["project"]  # the console commands were the research code's
    for path in (ROOT / "torch_lpmppi").rglob("*.py"):
        text = path.read_text()
        # tqdm is optional: only torch_lpmppi/_progress.py imports it, and copes without it
        research = "experiments|spectral|benchmarks" + (
            "" if path.name == "_progress.py" else "|tqdm"
        )
        assert not re.search(rf"^\s*(from|import) ({research})\b", text, re.M), path


def test_progress_bars_are_optional(monkeypatch):
    """Without tqdm a library loop asked for a bar warns once and runs without one."""
    import sys

    from torch_lpmppi._progress import progress

    monkeypatch.setitem(sys.modules, "tqdm", None)
    monkeypatch.setitem(sys.modules, "tqdm.auto", None)
    with pytest.warns(UserWarning, match="needs tqdm"):
        assert progress(total=3) is None


def _clean_source(dest: pathlib.Path) -> pathlib.Path:
    """The checkout's tracked and untracked-but-not-ignored files copied to ``dest`` (what a fresh
    clone has, plus work in progress): a local ``build/`` or ``*.egg-info/SOURCES.txt`` left by an
    older install would otherwise leak old files into the wheel. Outside a git checkout: the
    tree."""
    import shutil

    ls = subprocess.run(
        ["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"],
        cwd=ROOT,
        capture_output=True,
    )
    if ls.returncode != 0:
        return ROOT
    for rel in filter(None, ls.stdout.decode().split("\0")):
        src = ROOT / rel
        if src.is_file():
            (dest / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dest / rel)
    return dest


def _requirement_closure(requirements) -> set[str]:
    """The installed distributions ``requirements`` need, transitively (environment markers and
    extras evaluated as pip would)."""
    from packaging.requirements import Requirement

    seen, todo = set(), [(Requirement(r), ()) for r in requirements]
    while todo:
        req, extras = todo.pop()
        if req.marker is not None and not any(
            req.marker.evaluate({"extra": e}) for e in (extras or ("",))
        ):
            continue
        name = req.name.lower().replace("_", "-")
        if name in seen:
            continue
        seen.add(name)
        todo += [(Requirement(r), tuple(req.extras)) for r in (md.requires(req.name) or [])]
    return seen


def _expose(dists, folder: pathlib.Path) -> None:
    """Symlink the installed files of ``dists`` (top-level packages, modules, metadata) into
    ``folder``."""
    folder.mkdir()
    for name in dists:
        dist = md.distribution(name)
        base = pathlib.Path(dist.locate_file(""))
        tops = {pathlib.Path(f).parts[0] for f in dist.files or [] if not str(f).startswith("..")}
        for top in tops - {"__pycache__"}:
            if (base / top).exists() and not (folder / top).exists():
                (folder / top).symlink_to(base / top)


def _extras_import_names() -> set[str]:
    """Import names of the packages of the optional extras (a library module may need one)."""
    wanted = {
        re.split(r"[<>=!~;\[ ]", r)[0].lower().replace("_", "-")
        for reqs in PYPROJECT["project"]["optional-dependencies"].values()
        for r in reqs
    }
    return {
        mod
        for mod, dists in md.packages_distributions().items()
        if any(d.lower().replace("_", "-") in wanted for d in dists)
    }


@pytest.mark.slow
def test_wheel_is_the_library_only_and_works_with_only_its_declared_dependencies(tmp_path):
    """Build the wheel from a clean copy, install it into a fresh venv that sees only the declared
    dependencies (and what they need), then: every module of the library imports (one that needs
    an optional extra's package may say so, nothing else may be missing), the package docstring's
    example plans, the research folders are not importable, and the wheel ships no console
    command."""
    pip = [sys.executable, "-m", "pip"]
    build = subprocess.run(
        [
            *pip,
            "wheel",
            "--no-deps",
            "--no-build-isolation",
            "-q",
            "-w",
            str(tmp_path),
            str(_clean_source(tmp_path / "src")),
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert build.returncode == 0, build.stderr
    wheel = next(tmp_path.glob("torch_lpmppi-*.whl"))
    names = zipfile.ZipFile(wheel).namelist()
    tops = {n.split("/")[0] for n in names if not n.split("/")[0].endswith(".dist-info")}
    assert tops == {"torch_lpmppi"}
    inits = {
        p.parent.relative_to(ROOT).as_posix() for p in (ROOT / "torch_lpmppi").rglob("__init__.py")
    }
    assert inits <= {
        n.rsplit("/", 1)[0] for n in names if n.endswith("/__init__.py")
    }  # every sub-package
    assert "torch_lpmppi/py.typed" in names and "torch_lpmppi/models/assets/panda_arm.urdf" in names
    assert not [n for n in names if n.endswith((".zip", ".npz", ".db"))]
    assert not [n for n in names if n.endswith("entry_points.txt")]  # no console commands

    env = tmp_path / "venv"
    venv.create(env, with_pip=False)
    site = next(env.glob("lib/python*/site-packages"))
    deps = tmp_path / "deps"
    _expose(_requirement_closure(PYPROJECT["project"]["dependencies"]), deps)
    (site / "zz_deps.pth").write_text(f"{deps}\n")
    py = env / "bin" / "python"
    inst = subprocess.run(
        [*pip, "--python", str(py), "install", "--no-deps", "--no-index", "-q", str(wheel)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert inst.returncode == 0, inst.stderr
    outside = tmp_path / "elsewhere"
    outside.mkdir()
    probe = f"""
import importlib, importlib.util as u, pkgutil, sys, torch, torch_lpmppi as lp
optional = {sorted(_extras_import_names())!r}
for m in pkgutil.walk_packages(lp.__path__, "torch_lpmppi."):
    if m.name.endswith(".__main__"):  # a command line: importing it runs it
        continue
    try:
        importlib.import_module(m.name)
    except ModuleNotFoundError as err:
        assert err.name.split(".")[0] in optional, (m.name, err.name)
        print("needs an extra:", m.name, err.name)
pend = lp.models.Pendulum()
ctrl = lp.LPMPPI(pend.dynamics, pend.cost, nu=1, horizon=30, num_samples=256, sigma=1.0,
                 cutoff_hz=3.0, order=2, dt=pend.dt, u_min=-2, u_max=2, seed=0)
assert ctrl(torch.tensor([[3.14, 0.0]])).shape == (1, 1)
research = ("experiments", "spectral", "benchmarks", "tqdm", "optuna")
assert [u.find_spec(n) for n in research] == [None] * len(research)
print(lp.__file__)
"""
    out = subprocess.run(
        [str(py), "-c", probe], cwd=outside, capture_output=True, text=True, timeout=300
    )
    assert out.returncode == 0, out.stderr[-3000:]
    assert out.stdout.strip().splitlines()[-1].startswith(str(site))


def test_tests_cite_no_issue_and_no_file_outside_the_repository():
    """A test's docstrings and comments point to what is in the repository, not to a tracker or to
    notes elsewhere."""
    pattern = re.compile(
        r"\bissue\s*#?\d+|\bDESIGN(\.md| section)|/wor[k]/|\.\./share[d]|issue[']s", re.I
    )
    for path in sorted((ROOT / "tests").glob("*.py")):
        for lineno, line in enumerate(path.read_text().splitlines(), 1):
            assert not pattern.search(line), f"{path.name}:{lineno}: {line.strip()}"
