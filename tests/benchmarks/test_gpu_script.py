"""benchmarks/gpu.py, the GPU run kept ready while no GPU is lent: its CPU-equality check must
be able to report a difference (a check that always says "0 differ" is no check), and its
reduced grids must be the workloads of ../shared/bench/README.md scaled as documented.

Expected values are built here by hand (arrays with known differing runs; the README's grid
sizes), not taken from the script's output."""

import importlib.util
from pathlib import Path

import numpy as np

SCRIPT = Path(__file__).resolve().parents[2] / "benchmarks" / "gpu.py"
spec = importlib.util.spec_from_file_location("gpu_bench", SCRIPT)
gpu = importlib.util.module_from_spec(spec)
spec.loader.exec_module(gpu)


def _arrays(n=6, legs=1):
    rng = np.random.default_rng(0)
    phase = rng.random((n, legs))
    phase[0] = np.nan  # a never-defined run: NaN on both sides is equal
    return {"w/euler/float64/phase": phase, "w/euler/float64/cycles": np.full((n, legs), 9),
            "w/euler/float64/undefined": np.zeros((n, legs), int),
            "w/euler/float64/chatter": np.zeros(n, int)}  # fmt: skip


def test_check_counts_exactly_the_runs_that_differ():
    a, b = _arrays(), _arrays()
    assert gpu.compare(a, b) == ["w/euler/float64: 0 of 6 runs differ (max |phase difference| 0)"]
    b["w/euler/float64/phase"][2, 0] += 1e-13  # one ulp-scale phase change
    b["w/euler/float64/cycles"][4, 0] = 8  # one run with a cycle more or less
    b["w/euler/float64/chatter"][4] = 1  # same run: still one run
    (line,) = gpu.compare(a, b)
    assert line.startswith("w/euler/float64: 2 of 6 runs differ") and "1e-13" in line


def test_full_scale_grids_are_the_shared_workloads():
    """scale 1: 50 x 200 (Fig. 4B), 50 x 100 (Fig. 2), 256 x 256 x 64 (dense; alpha1 =
    -2(m+1)/256)."""
    sets = {n: gpu._grid_sets(n, 1.0) for n in gpu.WORKLOADS}
    assert "num = 50}" in sets["fig4b"][0] and sets["fig4b"][1] == "sweep.ic.num=200"
    assert sets["fig2"][1] == "sweep.ic.num=100"
    assert "num = 256}" in sets["dense"][0] and sets["dense"][1] == "sweep.ic.num=64"
    alphas = eval(sets["dense"][2].split("=", 1)[1])  # a TOML list is a Python list here
    assert alphas == [-2 * (m + 1) / 256 for m in range(256)]
