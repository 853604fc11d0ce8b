"""experiments/explore_cubes.ipynb: executed end to end (nbclient) on the quick cubes it makes
itself, so it cannot go stale, and stored without outputs.

The kernel is pinned to this interpreter: a ``python3`` kernelspec written into a temporary
``JUPYTER_PATH`` (searched before the user's and the environment's kernel directories), so a
kernelspec registered elsewhere for another Python cannot be picked up.
"""

import re
from pathlib import Path

import nbclient
import nbformat
import pytest
from ipykernel import kernelspec

NOTEBOOK = Path(__file__).resolve().parents[1] / "experiments" / "explore_cubes.ipynb"

pytestmark = pytest.mark.slow


def _code_cells(nb):
    return [c for c in nb.cells if c.cell_type == "code"]


def test_notebook_is_stored_without_outputs():
    nb = nbformat.read(NOTEBOOK, as_version=4)
    nbformat.validate(nb)
    cells = _code_cells(nb)
    assert cells
    for i, cell in enumerate(cells):
        assert cell.outputs == [], f"code cell {i} has stored outputs"
        assert cell.execution_count is None, f"code cell {i} has an execution count"
    assert nb.metadata.kernelspec.name == "python3"


@pytest.fixture(scope="module")
def executed(tmp_path_factory):
    """The notebook after a full run in a fresh working directory, and that directory."""
    tmp = tmp_path_factory.mktemp("notebook")
    jupyter = tmp / "jupyter"
    kernelspec.write_kernel_spec(jupyter / "kernels" / "python3")
    work = tmp / "cubes"
    with pytest.MonkeyPatch.context() as mp:  # the kernel inherits this environment
        mp.setenv("JUPYTER_PATH", str(jupyter))
        mp.setenv("LEGJAX_NOTEBOOK_DIR", str(work))
        nb = nbformat.read(NOTEBOOK, as_version=4)
        client = nbclient.NotebookClient(
            nb, timeout=300, kernel_name="python3", resources={"metadata": {"path": str(tmp)}}
        )
        client.execute()  # raises CellExecutionError on the first failing cell
    return nb, work


def _outputs(nb):
    return [o for c in _code_cells(nb) for o in c.outputs]


def _text(nb) -> str:
    return "".join(o.text for o in _outputs(nb) if o.output_type == "stream")


def test_notebook_runs_and_shows_the_comparison(executed):
    nb, work = executed
    assert not [o for o in _outputs(nb) if o.output_type == "error"]
    assert all(c.execution_count is not None for c in _code_cells(nb))
    text = _text(nb)
    # the quick cubes were made in the working directory named by LEGJAX_NOTEBOOK_DIR
    for name in ("pair.nc", "pair-theory.nc", "hexapod.nc"):
        assert f"{name}: made in" in text
        assert (work / name).is_file()
    # the cube's own config and hash are shown
    assert "config_hash:" in text and '[network]\npreset = "pair"' in text
    # legjax.cube.compare.table of the sweep against its theory cube
    assert "A: euler" in text and "B: theory" in text
    assert re.search(r"start\s+alpha\s+vbar\s+w1\s+l1\s+overlap\s+band_shift", text)
    assert "w1 over 16 of 16 slices" in text
    # the rerun from Python with an override
    assert "same config, same hash: True" in text
    assert "alpha = [-0.3]" in text
    # the density plots, the per-IC phases, W1, the network panels, the rerun
    pngs = [o for o in _outputs(nb) if "image/png" in o.get("data", {})]
    assert len(pngs) >= 6


def test_notebook_network_cube_matches_the_fig2_discussion(executed):
    text = _text(executed[0])
    r3 = float(re.search(r"max \|R3 - 1/2\| = ([0-9.]+)", text).group(1))
    l2 = float(re.search(r"max \|L2 - vbar/\(vbar\+1\)\| = ([0-9.]+)", text).group(1))
    assert r3 < 0.01  # cross-body antiphase with L3
    assert l2 < 0.01  # ipsilateral L2 at vbar / (vbar + 1)
