"""The README's quickstart runs as written and controls its system."""

import pathlib
import re

import torch

README = pathlib.Path(__file__).resolve().parents[1] / "README.md"


def test_readme_begins_with_the_two_commands():
    lines = [l for l in README.read_text().splitlines() if l.strip()]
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
    targets = re.findall(r"!\[[^\]]*\]\(([^)\s]+)\)", text) + re.findall(r"(?<!!)\[[^\]]*\]\(([^)#\s]+)", text)
    local = [t for t in targets if not re.match(r"[a-z]+://", t)]
    assert local, "no relative links found: the pattern no longer matches the README"
    missing = [t for t in local if not (README.parent / t).exists()]
    assert not missing, f"README links to missing files: {missing}"
