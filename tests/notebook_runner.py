"""Execute the notebooks in a background process, so their kernels compile on the core that
the rest of the (single-process) suite leaves idle. ``tests/conftest.py`` starts it when
``test_notebooks.py`` is collected; the tests wait for it and inspect the executed copies.

    python tests/notebook_runner.py OUT_DIR NOTEBOOK...
"""

import subprocess
import sys
import traceback
from pathlib import Path

NOTEBOOKS = sorted((Path(__file__).parents[1] / "notebooks").glob("*.ipynb"))


def executed_path(out: Path, notebook: Path) -> Path:
    """Where the executed copy of ``notebook`` is written."""
    return out / notebook.name


def error_path(out: Path, notebook: Path) -> Path:
    """Where the traceback of a failed execution of ``notebook`` is written."""
    return out / f"{notebook.stem}.error.txt"


def start(out: Path) -> subprocess.Popen:
    """Start executing every notebook (one after the other) into ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    argv = [sys.executable, __file__, str(out), *map(str, NOTEBOOKS)]
    return subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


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
    main(Path(sys.argv[1]), [Path(p) for p in sys.argv[2:]])
