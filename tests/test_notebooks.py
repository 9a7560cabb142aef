"""The notebooks run top to bottom in a fresh kernel, draw their figures, and are stored clean."""

import nbformat
import notebook_runner
import pytest
from notebook_runner import NOTEBOOKS


@pytest.fixture(scope="module")
def executed(request):
    """The folder of executed notebooks (the run conftest started, or one started now)."""
    out = getattr(request.config, "notebook_run", None)
    if out is None:
        out = notebook_runner.run_folder(None)
        notebook_runner.start(out)
    assert notebook_runner.wait(out, timeout=900) == "ok"
    return out


def test_both_notebooks_exist():
    assert [p.name for p in NOTEBOOKS] == ["decision_paths.ipynb", "uncertainty_sweep.ipynb"]


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_notebook_is_stored_without_outputs(path):
    book = nbformat.read(path, as_version=4)
    for cell in book.cells:
        if cell.cell_type == "code":
            assert cell.outputs == [] and cell.execution_count is None


def code_outputs(book, kind):
    return [
        o for c in book.cells if c.cell_type == "code" for o in c.outputs if o.output_type == kind
    ]


@pytest.mark.parametrize(
    "name, text, figures",
    [
        ("decision_paths", ["status:", "V(start) =", "walls, 1 polygon", "outcome:"], 6),
        ("uncertainty_sweep", ["episodes in", "Wilson 95 %"], 2),
    ],
)
def test_notebook_runs_and_draws(executed, name, text, figures):
    notebook = next(p for p in NOTEBOOKS if p.stem == name)
    error = notebook_runner.error_path(executed, notebook)
    assert not error.exists(), error.read_text()
    book = nbformat.read(notebook_runner.executed_path(executed, notebook), as_version=4)
    printed = "".join(o.get("text", "") for o in code_outputs(book, "stream"))
    for fragment in text:
        assert fragment in printed
    assert "nan" not in printed.lower()
    images = [o for o in code_outputs(book, "display_data") if "image/png" in o.data]
    assert len(images) == figures
