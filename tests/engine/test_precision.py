"""float32 against float64: single-precision rounding moves a few switches by one step.

At the paper's dt = 0.01 (v_p = 1, D = 2) the sender starts on the step lattice, and where it
keeps landing exactly on its thresholds the rounding of the running sum decides the landings,
differently in each precision; its Euler period then differs between the precisions and the
neutrally stable phase drifts apart (docs/numerics.md, "Euler drift"). The speeds are therefore
those where the drift criterion (``legjax.cube.drift``) rules out landings in both precisions
(``conftest.drift_free_speeds``); there the two must agree within a bin for 99 % of the runs.
Catches a float32 path that rounds a step size, a threshold or the phase statistics wrongly.
"""

import numpy as np
from conftest import BIN, drift_free_speeds, small_cfg

from legjax.cube import reduce
from legjax.engine import simulate

DT = 0.01  # the paper's step
SPEEDS = drift_free_speeds(8, dtypes=("float64", "float32"))


def test_float32_matches_float64_within_a_bin_for_99_percent_of_runs():
    agree, total = 0, 0
    for mechanism, alpha in [(1, -0.6), (2, 0.25), (3, 0.5)]:
        res = {}
        for dtype in ("float64", "float32"):
            cfg = small_cfg(
                network={"mechanism": mechanism},
                sweep={"vbar": SPEEDS, "alpha": [alpha], "ic": {"num": 25}},
                integrate={"dtype": dtype, "dt": DT, "transient": 50.0, "window": 100.0},
            )  # fmt: skip
            state, params, _ = simulate.pair_grid(cfg)
            assert state.x.dtype == np.dtype(dtype)
            out = simulate.run_chunks(
                state, params, n_transient=cfg.n_transient, n_window=cfg.n_window,
                chunk_size=4096,
            )  # fmt: skip
            assert out["phase"].dtype == np.dtype(dtype)
            res[dtype] = out["phase"].astype(float)
        d = np.abs(reduce.circ_distance(res["float32"], res["float64"]))
        both = ~np.isnan(d)
        agree += int(np.sum(d[both] <= BIN))
        total += d.size
    fraction = agree / total
    print(f"float32 within one bin of float64: {agree}/{total} = {fraction:.4f}")
    assert fraction >= 0.99
