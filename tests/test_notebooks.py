"""Execute the notebooks top to bottom (small settings) in a kernel running this interpreter."""

import json
import sys
from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")
pytest.importorskip("ipykernel")
pytest.importorskip("matplotlib")

ROOT = Path(__file__).resolve().parent.parent
NOTEBOOKS = {
    "quickstart.ipynb": {"LPMPPI_NB_STEPS": "40", "LPMPPI_NB_SAMPLES": "64"},
    "racing.ipynb": {"LPMPPI_NB_DURATION": "2.0", "LPMPPI_NB_SAMPLES": "20"},
    "spectral.ipynb": {"LPMPPI_NB_SEEDS": "4", "LPMPPI_NB_MAX_STEPS": "200"},
    "world_model.ipynb": {
        "LPMPPI_NB_RANDOM_EPISODES": "3",
        "LPMPPI_NB_DATA_STEPS": "100",
        "LPMPPI_NB_EPOCHS": "5",
        "LPMPPI_NB_HIDDEN": "32",
        "LPMPPI_NB_STEPS": "30",
    },
}


def _kernel_manager(tmp_path):
    """A KernelManager whose kernel is ``sys.executable -m ipykernel_launcher`` (no installed
    kernelspec needed)."""
    from jupyter_client.kernelspec import KernelSpecManager
    from jupyter_client.manager import KernelManager

    spec_dir = tmp_path / "kernels" / "lpmppi-python"
    spec_dir.mkdir(parents=True)
    (spec_dir / "kernel.json").write_text(
        json.dumps(
            {
                "argv": [sys.executable, "-m", "ipykernel_launcher", "-f", "{connection_file}"],
                "display_name": "torch-lpmppi test kernel",
                "language": "python",
            }
        )
    )
    ksm = KernelSpecManager(kernel_dirs=[str(tmp_path / "kernels")])
    return KernelManager(kernel_name="lpmppi-python", kernel_spec_manager=ksm)


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(NOTEBOOKS))
def test_notebook_runs(name, tmp_path, monkeypatch):
    for key, value in NOTEBOOKS[name].items():
        monkeypatch.setenv(key, value)
    monkeypatch.setenv("MPLBACKEND", "Agg")
    monkeypatch.delenv("PYTHONPATH", raising=False)  # run from notebooks/: each finds the root
    nb = nbformat.read(ROOT / "notebooks" / name, as_version=4)
    assert all(c.get("outputs", []) == [] for c in nb.cells if c.cell_type == "code"), (
        "outputs must be stripped in git"
    )
    client = nbclient.NotebookClient(
        nb,
        km=_kernel_manager(tmp_path),
        timeout=300,
        resources={"metadata": {"path": str(ROOT / "notebooks")}},
    )
    client.execute()
    errors = [
        o for c in nb.cells if c.cell_type == "code" for o in c.outputs if o.output_type == "error"
    ]
    assert not errors
