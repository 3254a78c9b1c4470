"""Every notebook in notebooks/ runs top to bottom (nbclient, kernel python3 on this interpreter)."""

import os
import sys
import time
from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")
from jupyter_client.kernelspec import KernelSpec, KernelSpecManager  # noqa: E402
from jupyter_client.manager import KernelManager  # noqa: E402

NOTEBOOKS = sorted((Path(__file__).resolve().parents[1] / "notebooks").glob("*.ipynb"))
#: Each notebook is small: it must run well within this budget on a 2-core machine.
MAX_SECONDS = 60.0

pytestmark = pytest.mark.notebook


class _ThisInterpreter(KernelSpecManager):
    """The ``python3`` kernel always runs on ``sys.executable`` (the venv under test)."""

    def get_kernel_spec(self, kernel_name):
        return KernelSpec(
            argv=[sys.executable, "-m", "ipykernel_launcher", "-f", "{connection_file}"],
            display_name="Python 3",
            language="python",
            env={"MPLBACKEND": "Agg"},
        )


def test_the_five_notebooks_exist_without_outputs():
    names = [p.stem for p in NOTEBOOKS]
    assert names == ["01_build_and_simulate", "02_linearize", "03_arm_meshcat", "04_compare_features", "05_curved_part"]
    for p in NOTEBOOKS:
        nb = nbformat.read(p, as_version=4)
        code = [c for c in nb.cells if c.cell_type == "code"]
        assert code and all(not c.outputs and c.execution_count is None for c in code), p.name


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_runs(path, tmp_path, monkeypatch):
    monkeypatch.setenv("MPLBACKEND", "Agg")
    nb = nbformat.read(path, as_version=4)
    km = KernelManager(kernel_name="python3", kernel_spec_manager=_ThisInterpreter())
    client = nbclient.NotebookClient(
        nb, km=km, timeout=120, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}}
    )
    t0 = time.perf_counter()
    client.execute()
    wall = time.perf_counter() - t0
    errors = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs if o.output_type == "error"]
    assert not errors
    assert wall < MAX_SECONDS, f"{path.name} took {wall:.1f} s"
    assert os.environ["MPLBACKEND"] == "Agg"
