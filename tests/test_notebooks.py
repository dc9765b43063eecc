"""Every notebook in notebooks/ runs top to bottom without a cell error (in quick mode).

The notebooks are found by glob, so a new notebook is tested as soon as it is added. Each
runs in a fresh temporary working directory (a notebook that writes files leaves nothing in
the repository) with ``PWAQR_QUICK=1``, which every notebook must honour by shrinking its
sweeps, and ``MPLBACKEND=Agg``, so that no display is needed.
"""

from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

NOTEBOOKS = sorted((Path(__file__).resolve().parents[1] / "notebooks").glob("*.ipynb"))
#: Seconds allowed per cell; quick mode keeps each notebook far below this.
CELL_TIMEOUT = 600


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[path.name for path in NOTEBOOKS])
def test_notebook_runs(path, tmp_path, monkeypatch):
    # The kernel inherits this process's environment.
    monkeypatch.setenv("PWAQR_QUICK", "1")
    monkeypatch.setenv("MPLBACKEND", "Agg")
    notebook = nbformat.read(path, as_version=4)
    client = NotebookClient(notebook, timeout=CELL_TIMEOUT, kernel_name="python3",
                            resources={"metadata": {"path": str(tmp_path)}})
    # A cell error raises CellExecutionError, naming the cell and the traceback.
    client.execute()
