"""Execute the notebooks in a background process, started when the suite starts, so that
their kernels compile beside the tests instead of after them. ``tests/conftest.py`` starts
it when ``test_notebooks.py`` is collected (in one pytest-xdist worker, into a folder named
by the test run, which every worker can find); the tests wait for it and inspect the
executed copies.

    python tests/notebook_runner.py OUT_DIR NOTEBOOK...
"""

import os
import subprocess
import sys
import tempfile
import time
import traceback
from pathlib import Path

NOTEBOOKS = sorted((Path(__file__).parents[1] / "notebooks").glob("*.ipynb"))


def executed_path(out: Path, notebook: Path) -> Path:
    """Where the executed copy of ``notebook`` is written."""
    return out / notebook.name


def error_path(out: Path, notebook: Path) -> Path:
    """Where the traceback of a failed execution of ``notebook`` is written."""
    return out / f"{notebook.stem}.error.txt"


def finished_path(out: Path) -> Path:
    """Written (with the run's exit word) when every notebook of the run into ``out`` ran."""
    return out / "finished"


def run_folder(run_id: str | None) -> Path:
    """The folder of this test run's notebooks: one per xdist run id, else a fresh one."""
    if run_id is None:
        return Path(tempfile.mkdtemp(prefix="jaxnav-notebooks-"))
    return Path(tempfile.gettempdir()) / f"jaxnav-notebooks-{run_id}"


def start(out: Path) -> subprocess.Popen:
    """Start executing every notebook (one after the other) into ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    argv = [sys.executable, __file__, str(out), *map(str, NOTEBOOKS)]
    return subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def wait(out: Path, timeout: float) -> str:
    """Wait for the run into ``out`` to finish; its exit word ("ok"), or "timed out"."""
    deadline = time.monotonic() + timeout
    while not finished_path(out).exists():
        if time.monotonic() > deadline:
            return "timed out"
        time.sleep(0.5)
    return finished_path(out).read_text()


def main(out: Path, notebooks: list[Path]) -> None:
    import nbformat
    from nbclient import NotebookClient

    for notebook in notebooks:
        book = nbformat.read(notebook, as_version=4)
        try:
            client = NotebookClient(
                book, timeout=300, kernel_name="python3", resources={"metadata": {"path": out}}
            )
            client.execute()
        except Exception:
            error_path(out, notebook).write_text(traceback.format_exc())
        nbformat.write(book, executed_path(out, notebook))


if __name__ == "__main__":
    folder, word = Path(sys.argv[1]), "ok"
    try:
        main(folder, [Path(p) for p in sys.argv[2:]])
    except Exception:  # the waiting test reports it, instead of timing out
        word = f"crashed:\n{traceback.format_exc()}"
    finally:
        tmp = finished_path(folder).with_suffix(".tmp")
        tmp.write_text(word)
        os.replace(tmp, finished_path(folder))
