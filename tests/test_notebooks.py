"""Both notebooks run top to bottom (with a tiny budget), so they cannot rot."""

import pathlib

import nbformat
import pytest
from nbclient import NotebookClient

NOTEBOOKS = pathlib.Path(__file__).resolve().parents[1] / "notebooks"


@pytest.mark.parametrize("name", ["quickstart.ipynb", "reproduce_figures.ipynb"])
def test_notebook_runs(name, tmp_path, monkeypatch):
    # The notebooks read their budget and output folder from these variables; the kernel inherits them.
    monkeypatch.setenv("SB3_ADAMA_NOTEBOOK_TIMESTEPS", "1100")
    monkeypatch.setenv("SB3_ADAMA_NOTEBOOK_SEEDS", "1")
    monkeypatch.setenv("SB3_ADAMA_NOTEBOOK_WORKERS", "1")
    monkeypatch.setenv("SB3_ADAMA_NOTEBOOK_DIR", str(tmp_path / "runs"))
    notebook = nbformat.read(NOTEBOOKS / name, as_version=4)
    NotebookClient(
        notebook, timeout=300, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}}
    ).execute()
    outputs = [output for cell in notebook.cells if cell.cell_type == "code" for output in cell.outputs]
    assert not [output for output in outputs if output.output_type == "error"]
    images = [output for output in outputs if "image/png" in output.get("data", {})]
    if name == "quickstart.ipynb":
        assert len(images) == 1  # the learning rates
        assert any("<script" in output.get("data", {}).get("text/html", "") for output in outputs)  # the animation
    else:
        assert len(images) == 4  # Figures 3, 4-5, 6 and 8b
        assert len(list((tmp_path / "runs").glob("maddpg/*/*/seed_*/done.json"))) == 5
