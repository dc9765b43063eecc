"""Every notebook in notebooks/ runs top to bottom (in quick mode), shows its pictures
inline, writes nothing into the repository and shows progress in its long cells.

The notebooks are found by glob, so a new notebook is tested as soon as it is added. Each
runs in ``notebooks/``, where Jupyter starts it, with ``PWAQR_QUICK=1``, which every
notebook must honour by shrinking its sweeps, and ``MPLBACKEND=Agg``, so that no display is
needed; the notebooks select the inline backend themselves, so their figures are PNG
outputs as in Jupyter. Checked per notebook:

* no cell error (CellExecutionError names the cell and the traceback);
* the repository is unchanged: the same files, none modified (``__pycache__`` aside);
* every cell that draws with pyplot or a ``*_figure`` function shows a PNG, and every cell
  that records Meshcat shows the recording inline (an iframe with the page as ``srcdoc``);
* no output warns "Consider using IPython.display.IFrame" or links a live Meshcat viewer
  (``localhost``), which the inline recording makes pointless;
* a cell that runs longer than :data:`PROGRESS_AFTER` seconds shows a progress bar.
"""

import re
import subprocess
from datetime import datetime
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = sorted((ROOT / "notebooks").glob("*.ipynb"))
#: Seconds allowed per cell; quick mode keeps each notebook far below this.
CELL_TIMEOUT = 600
#: A cell longer than this (s) must show progress while it runs.
PROGRESS_AFTER = 10.0
#: Code that draws a matplotlib figure, and code that records Meshcat.
DRAWS = re.compile(r"\bplt\.|\w_figure\(")
RECORDS = re.compile(r"record_\w*\(")
#: tqdm's text bar ("40%|████"); a widget bar is an output of its own type.
BAR = re.compile(r"\d+%\|")
WIDGET = "application/vnd.jupyter.widget-view+json"


def snapshot(root: Path) -> dict[str, float]:
    """``{relative path: modification time}`` of every file under ``root`` but ``.git`` and
    the byte-code caches (the kernel's imports write those)."""
    return {str(path.relative_to(root)): path.stat().st_mtime_ns
            for path in root.rglob("*")
            if path.is_file() and ".git" not in path.parts and "__pycache__" not in path.parts}


def git_status(root: Path) -> str | None:
    """``git status --porcelain --ignored`` of the repository, byte-code caches aside (None
    outside a git checkout)."""
    if not (root / ".git").exists():
        return None
    lines = subprocess.run(["git", "status", "--porcelain", "--ignored", "--untracked-files=all"],
                           cwd=root, capture_output=True, text=True, check=True).stdout
    return "\n".join(line for line in lines.splitlines() if "__pycache__" not in line)


def seconds(cell) -> float:
    timing = cell.metadata.get("execution", {})
    start, end = (datetime.fromisoformat(timing[key].replace("Z", "+00:00"))
                  for key in ("iopub.execute_input", "shell.execute_reply"))
    return (end - start).total_seconds()


def texts(cell) -> list[str]:
    """Every text an output of ``cell`` shows (streams, HTML and plain text)."""
    found = []
    for output in cell.outputs:
        if output.output_type == "stream":
            found.append(output.text)
        for kind in ("text/plain", "text/html"):
            if kind in output.get("data", {}):
                found.append(output.data[kind])
        if output.output_type == "error":
            found.append("\n".join(output.traceback))
    return found


def shows(cell, kind: str) -> bool:
    return any(kind in output.get("data", {}) for output in cell.outputs)


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[path.name for path in NOTEBOOKS])
def test_notebook_runs_shows_its_pictures_and_writes_nothing(path, monkeypatch):
    # The kernel inherits this process's environment.
    monkeypatch.setenv("PWAQR_QUICK", "1")
    monkeypatch.setenv("MPLBACKEND", "Agg")
    files, status = snapshot(ROOT), git_status(ROOT)
    notebook = nbformat.read(path, as_version=4)
    client = NotebookClient(notebook, timeout=CELL_TIMEOUT, kernel_name="python3",
                            resources={"metadata": {"path": str(path.parent)}})
    client.execute()
    after = snapshot(ROOT)
    assert sorted(set(after) - set(files)) == [], "the notebook wrote these files"
    assert sorted(name for name in files if after.get(name) != files[name]) == [], \
        "the notebook changed or removed these files"
    assert git_status(ROOT) == status
    for index, cell in enumerate(notebook.cells):
        if cell.cell_type != "code":
            continue
        where = f"{path.name}, cell {index}"
        shown = "\n".join(texts(cell))
        if DRAWS.search(cell.source):
            assert shows(cell, "image/png"), f"{where} draws a figure but shows none"
        if RECORDS.search(cell.source):
            assert "<iframe srcdoc=" in shown, f"{where} records Meshcat but does not show it"
        assert "Consider using IPython.display.IFrame" not in shown, where
        assert "localhost:" not in shown, f"{where} links a live viewer"
        if seconds(cell) > PROGRESS_AFTER:
            assert BAR.search(shown) or shows(cell, WIDGET), (
                f"{where} ran {seconds(cell):.0f} s without a progress bar")


def test_inline_html_shows_the_page_without_a_warning(recwarn):
    import html

    from IPython.display import HTML

    from pwaqr_drake.drake.meshcat import inline_html

    page = '<html><body><script>let s = "a & b";</script>\'quoted\'</body></html>'
    shown = HTML(inline_html(page, height=300)).data
    assert not [w for w in recwarn if "IFrame" in str(w.message)]
    (srcdoc,) = re.findall(r'<iframe srcdoc="([^"]*)"', shown)
    assert html.unescape(srcdoc) == page and 'height="300"' in shown


def test_offline_meshcat_logs_no_viewer_link(caplog):
    import logging

    from pwaqr_drake.drake.meshcat import offline_meshcat

    logger = logging.getLogger("drake")
    with caplog.at_level(logging.INFO, logger="drake"):
        meshcat = offline_meshcat()
    assert meshcat.port() > 0
    assert not [r for r in caplog.records if "localhost" in r.getMessage()]
    assert logger.level == logging.INFO     # the level is restored
