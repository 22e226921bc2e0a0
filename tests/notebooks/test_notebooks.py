"""The notebooks: committed without outputs, and each runs top to bottom in a fresh kernel (tiny budget).

The executed copies go to pytest's tmp dir, never back into ``notebooks/``. The kernel is the ``python3`` kernel
of the interpreter running the tests (the venv): ``JUPYTER_PATH`` puts ``sys.prefix``'s kernel specs first, and a
first injected cell checks ``sys.prefix`` inside the kernel.
"""
from __future__ import annotations

import os
import sys
import time
from pathlib import Path

import nbformat
import pytest
from jupyter_client.kernelspec import KernelSpecManager, NoSuchKernel
from nbclient import NotebookClient

REPO = Path(__file__).resolve().parents[2]
NOTEBOOK_DIR = REPO / "notebooks"
EXPECTED = ("01_environment.ipynb", "02_rank_based_replay.ipynb", "03_training.ipynb", "04_reuse.ipynb")
NOTEBOOKS = sorted(NOTEBOOK_DIR.glob("*.ipynb"))
KERNEL_NAME = "python3"
TIME_LIMIT_S = float(os.environ.get("FLOCK_NOTEBOOK_TIME_LIMIT", "120"))  # target: < 60 s each on 2 cores
CELL_TIMEOUT_S = 300
PREFIX_MARK = "KERNEL_PREFIX="


def _ids(paths: list[Path]) -> list[str]:
    return [path.stem for path in paths]


def test_the_four_notebooks_are_there():
    missing = set(EXPECTED) - {path.name for path in NOTEBOOKS}
    assert not missing, f"missing notebooks: {sorted(missing)}"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=_ids(NOTEBOOKS))
def test_committed_notebook_has_no_outputs(path: Path):
    nb = nbformat.read(path, as_version=4)
    nbformat.validate(nb)
    assert nb.metadata["kernelspec"]["name"] == KERNEL_NAME
    code = [cell for cell in nb.cells if cell.cell_type == "code"]
    assert code, f"{path.name} has no code cells"
    dirty = [i for i, cell in enumerate(nb.cells)
             if cell.cell_type == "code" and (cell.outputs or cell.execution_count is not None)]
    assert not dirty, f"{path.name}: cells {dirty} carry outputs or execution counts; clear them before committing"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=_ids(NOTEBOOKS))
def test_notebook_has_a_budget_switch_in_its_first_code_cell(path: Path):
    nb = nbformat.read(path, as_version=4)
    first = next(cell for cell in nb.cells if cell.cell_type == "code")
    assert 'os.environ.get("FLOCK_NOTEBOOK_BUDGET", "full")' in first.source


@pytest.fixture
def venv_kernel(monkeypatch: pytest.MonkeyPatch) -> str:
    """Makes ``python3`` resolve to this interpreter's kernel spec (the venv's), and returns its name."""
    venv_share = Path(sys.prefix) / "share" / "jupyter"
    monkeypatch.setenv("JUPYTER_PATH", os.pathsep.join([str(venv_share), os.environ.get("JUPYTER_PATH", "")]))
    try:
        spec = KernelSpecManager().get_kernel_spec(KERNEL_NAME)
    except NoSuchKernel:
        pytest.fail(f"no '{KERNEL_NAME}' kernel spec; run `{sys.executable} -m ipykernel install --sys-prefix`")
    launcher = spec.argv[0]
    # jupyter_client starts a spec whose argv[0] is "python" with sys.executable; any other path must be ours.
    if launcher not in {"python", "python3", f"python{sys.version_info[0]}.{sys.version_info[1]}"}:
        assert Path(launcher).resolve().is_relative_to(Path(sys.prefix).resolve()), (
            f"kernel '{KERNEL_NAME}' at {spec.resource_dir} runs {launcher}, not this venv ({sys.prefix})")
    return KERNEL_NAME


@pytest.mark.integration
@pytest.mark.parametrize("path", NOTEBOOKS, ids=_ids(NOTEBOOKS))
def test_notebook_runs_top_to_bottom(path: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, venv_kernel: str,
                                     record_property):
    monkeypatch.setenv("FLOCK_NOTEBOOK_BUDGET", "tiny")
    monkeypatch.setenv("FLOCK_NOTEBOOK_OUT", str(tmp_path / "files"))
    monkeypatch.setenv("OMP_NUM_THREADS", "1")
    monkeypatch.delenv("MPLBACKEND", raising=False)  # as in a user's Jupyter: the notebooks pick their backend
    nb = nbformat.read(path, as_version=4)
    probe = nbformat.v4.new_code_cell(f"import sys; print('{PREFIX_MARK}' + sys.prefix)")
    nb.cells.insert(0, probe)
    workdir = tmp_path / "cwd"
    workdir.mkdir()
    client = NotebookClient(nb, kernel_name=venv_kernel, timeout=CELL_TIMEOUT_S,
                            resources={"metadata": {"path": str(workdir)}})
    start = time.perf_counter()
    try:
        client.execute()
    finally:
        elapsed = time.perf_counter() - start
        nbformat.write(nb, tmp_path / path.name)
    record_property("seconds", round(elapsed, 1))
    print(f"{path.name}: {elapsed:.1f} s (executed copy: {tmp_path / path.name})")

    prefix = "".join(out.get("text", "") for out in nb.cells[0].outputs).strip()
    assert prefix == PREFIX_MARK + sys.prefix, f"the kernel ran in {prefix!r}, not in {sys.prefix!r}"
    outputs = [out for cell in nb.cells if cell.cell_type == "code" for out in cell.outputs]
    assert not [out for out in outputs if out.output_type == "error"]
    images = [out for out in outputs if out.output_type in ("display_data", "execute_result")
              and ({"image/png", "image/gif"} & set(out.get("data", {})))]
    assert images, f"{path.name} displayed no figure"
    assert elapsed < TIME_LIMIT_S, f"{path.name} took {elapsed:.0f} s with the tiny budget (limit {TIME_LIMIT_S:.0f} s)"
