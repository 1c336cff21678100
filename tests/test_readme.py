"""The README's quickstart runs as written and controls its system."""

import pathlib
import re

import torch

README = pathlib.Path(__file__).resolve().parents[1] / "README.md"


def test_readme_begins_with_the_two_commands():
    lines = [line for line in README.read_text().splitlines() if line.strip()]
    block = lines[lines.index("```bash") + 1 : lines.index("```bash") + 3]
    assert "experiments.demo" in block[0] and "pytest" in block[1]
    ci = (README.parent / ".ci" / "run").read_text()
    assert block[1].split("#")[0].strip() in ci


def test_readme_quickstart_runs_and_drives_the_double_integrator_home():
    code = re.search(r"```python\n(.*?)```", README.read_text(), re.S).group(1)
    ns: dict = {}
    exec(compile(code, "README quickstart", "exec"), ns)
    assert ns["u"].shape == (4, 1)
    ctrl, f = ns["ctrl"], ns["f"]
    x = torch.tensor([[1.0, 0.0], [-1.0, 0.0], [0.5, 0.5], [0.0, -1.0]])
    start = x.norm(dim=1)
    for _ in range(60):
        x = f(x, ctrl(x))
    assert torch.all(x.norm(dim=1) < 0.25 * start.max())


def test_readme_links_and_images_point_to_files_in_the_repository():
    """Every relative link and image of the README names a file of the checkout (a renamed report
    or a removed figure leaves a broken image otherwise)."""
    text = README.read_text()
    targets = re.findall(r"!\[[^\]]*\]\(([^)\s]+)\)", text) + re.findall(
        r"(?<!!)\[[^\]]*\]\(([^)#\s]+)", text
    )
    local = [t for t in targets if not re.match(r"[a-z]+://", t)]
    assert local, "no relative links found: the pattern no longer matches the README"
    missing = [t for t in local if not (README.parent / t).exists()]
    assert not missing, f"README links to missing files: {missing}"


def test_readme_is_short_and_points_to_the_documentation():
    text = README.read_text()
    assert len(text.splitlines()) <= 200
    for target in (
        "docs/reproduction.md",
        "docs/guide/coming_from_pytorch_mppi.md",
        "CONTRIBUTING.md",
        "CITATION.cff",
        "LICENSE",
        "git clone --depth 1",
    ):
        assert target in text, target


def test_readme_names_the_platform_of_the_main_job_table():
    """The demo's numbers are deterministic per platform only: the table names its CPU."""
    text = README.read_text()
    section = text.split("## Main job", 1)[1].split("\n## ", 1)[0]
    assert re.search(r"Measured on an? (AMD|Intel) \w+", section)
    assert "per platform" in section


def _verdict(cell: str) -> str:
    return re.sub(r"[\[\]]", "", cell).split("(")[0].strip().split()[0]


def test_readme_claims_verdicts_are_those_of_the_generated_reproduction_page():
    """Each row of the README's compact claims table carries the verdict the generated claims
    table (docs/reproduction.md, computed from the committed data) gives the same claim."""
    text = README.read_text()
    rows = [
        ln
        for ln in text.split("## Results", 1)[1].split("\n## ", 1)[0].splitlines()
        if ln.startswith("| ") and not ln.startswith("| claim")
    ]
    full = (README.parent / "docs" / "reproduction.md").read_text()
    full_rows = [
        ln
        for ln in full.splitlines()
        if ln.startswith("| ") and not ln.startswith("| paper's claim")
    ]
    full_rows = [r for r in full_rows if "not a paper claim" not in r.split("|")[1]]
    assert len(rows) == len(full_rows) >= 8  # one row per paper claim, in the same order
    for row, want in zip(rows, full_rows):
        claim, _, verdict = [c.strip() for c in row.strip("|").split("|")]
        want_verdict = want.strip("|").split("|")[4]
        assert _verdict(verdict) == _verdict(want_verdict), claim
        page = re.search(r"\]\(docs/([^)]+)\)", verdict).group(1)
        assert f"]({page})" in want_verdict, claim
