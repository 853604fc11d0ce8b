"""float32 against float64: single-precision rounding moves a few switches by one step.

The comparison uses dt = 0.0093, not the paper's 0.01. With dt = 0.01, v_p = 1 and D = 2 the
sender lands *exactly* on IAEP after 200 steps (and every leg started on that lattice does), so
whether it switches at step 200 or 201 is decided by the rounding of the accumulated sum: the
two precisions then take different Euler periods, and the neutrally stable phase drifts apart
(measured: only 42 % (M1), 43 % (M2), 82 % (M3) of runs agree within a bin at dt = 0.01, versus
100 %, 100 %, 99.5 % at dt = 0.0093). See docs/numerics.md.
"""

import numpy as np
from conftest import BIN, small_cfg

from legjax.cube import reduce
from legjax.engine import simulate

DT = 0.0093  # incommensurate with D / v_p (215.05 steps): no switch sits on a knife edge


def test_float32_matches_float64_within_a_bin_for_99_percent_of_runs():
    agree, total = 0, 0
    for mechanism, alpha in [(1, -0.6), (2, 0.25), (3, 0.5)]:
        res = {}
        for dtype in ("float64", "float32"):
            cfg = small_cfg(
                network={"mechanism": mechanism},
                sweep={"vbar": {"start": 0.3, "stop": 1.0, "num": 8}, "alpha": [alpha],
                       "ic": {"num": 25}},
                integrate={"dtype": dtype, "dt": DT, "transient": 5376 * DT, "window": 10752 * DT},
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
