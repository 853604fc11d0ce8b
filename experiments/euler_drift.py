"""Which speeds drift under Euler at dt = 0.01: criterion (D3) of legjax.cube.drift against the
measured W1 of the Fig. 4B protocol (configs/fig4b.toml: M1, alpha1 = -0.6, 200 retraction
starts, 50 s + 100 s) on 2053 speeds in [0.1, 1]: every whole-step speed (200/vbar = N, the
sender's retraction in steps, N = 200..2000; N = 199 m puts the receivers' starts on the
sender's lattice too), the paper's 50, 0.43, 0.67, 0.91 and 200 uniform ones. "Drifts": W1 to
the theory > 0.0075. The theory is taken in rationals (Fraction of each float input) and, as
shipped, in floats (``legjax theory``).

    python experiments/euler_drift.py          (about 3 min on 2 cores)
"""

from fractions import Fraction as F
from pathlib import Path

import numpy as np

import legjax
from legjax import config, theory
from legjax.cube import compare, drift
from legjax.theory.cube import run_theory

ROOT = Path(__file__).resolve().parents[1]
rng = np.random.default_rng(13)
V = np.unique(np.concatenate([200 / np.arange(200, 2001), np.linspace(0.1, 1, 50),
                              [0.43, 0.67, 0.91], rng.uniform(0.1, 1, 200)]))  # fmt: skip
cfg = config.load(ROOT / "configs" / "fig4b.toml", [f"sweep.vbar={V.tolist()}"])
geom = {k: F(getattr(cfg, k)) for k in ("iaep", "ipep", "c", "vp")}
exact = np.stack([
    theory.asymptotic(cfg.mechanism, F(v), F(cfg.alpha[0]), cfg.starts[0], **geom)
    .density().binned(cfg.bin_width) for v in V
])  # fmt: skip
eu, th = legjax.run_sweep(cfg), run_theory(cfg)
w1 = compare.circular_w1(eu["density"].values[0, 0], exact, cfg.bin_width)
w1_float = compare.distances(th, eu)["w1"].values[0, 0]
pred = drift.predict_drift(V, exact, dt=cfg.dt, n_transient=cfg.n_transient,
                           n_window=cfg.n_window, bin_width=cfg.bin_width)  # fmt: skip
whole = np.abs(200 / V - np.round(200 / V)) < 1e-9 * 200 / V
print(f"{len(V)} speeds, {whole.sum()} whole-step; drifts = W1 > {cfg.bin_width}")
for name, w in (("theory in rationals", w1), ("theory cube as shipped (floats)", w1_float)):
    obs = w > cfg.bin_width
    rows = (("drifts", pred.drifts), ("no drift", ~pred.drifts),
            ("  certain drift", pred.drifts & pred.certain), ("  bias decides", ~pred.certain),
            ("  certain none", ~pred.drifts & pred.certain))  # fmt: skip
    print(f"\nagainst the {name}: predicted (rows) vs observed\n"
          "predicted       | drifts | no drift")  # fmt: skip
    for label, m in rows:
        print(f"{label:15s} | {np.sum(m & obs):6d} | {np.sum(m & ~obs):8d}")
    for i in np.flatnonzero((pred.drifts != obs) | ~pred.certain):
        print(f"  vbar {V[i]:.6f} 200/vbar {200 / V[i]:8.3f} landings {pred.landings[i]:2.0f} "
              f"S {pred.shift[i]:+.4f} shifted {pred.w1[i]:.4f} measured {w[i]:.4f}")  # fmt: skip
none = ~pred.drifts & pred.certain
print(f"\ncertain no drift: measured W1 max {w1[none].max():.4f}; certain drift: measured W1 min "
      f"{w1[pred.drifts & pred.certain].min():.4f}; measured - W1(p*, p*(.-S)) in "
      f"[{np.min(w1 - pred.w1):.4f}, {np.max(w1 - pred.w1):.4f}]")  # fmt: skip
