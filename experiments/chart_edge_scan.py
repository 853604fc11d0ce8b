"""Chart cells beyond the paper's ranges, float against exact: crashes and wrong fields.

    python experiments/chart_edge_scan.py --seconds 3600 --seed 7     # an hour, one core

Draws (mechanism, vbar, alpha) at random: half of each from round values (vbar 0.25, 1, 3;
alpha 0.5, 2, 2.5, ...), where phases and breakpoints land exactly on band edges and
breakpoints, half uniform (vbar log-uniform in [0.02, 3], |alpha| up to 3; the paper's
charts stop at vbar = 1 and |alpha| <= 2.5). Each cell is classified by ``chart.classify``
with float inputs (the guarded walk) and with their ``Fraction`` values (the walk in
rationals, the reference), nx 201, n_max 60, and every field, compression included, is
compared. Prints each mismatch and crash with the cell, a progress line every 50 cells and
a summary; cells over ``--timeout`` seconds (both walks) are counted and skipped.

It found the compression's band-edge error (M2 at (3, 1e-6), docs/chart.md) in its first
dozen cells; the crash of the M3 chart at (0.8, 2.5) was found by the 400 x 400 chart.
"""

from __future__ import annotations

import argparse
import signal
import time
from fractions import Fraction

import numpy as np

from legjax.theory import chart

GEOM = dict(iaep=1.0, ipep=-1.0, c=0.1, vp=1.0)
ROUND_VBAR = (0.1, 0.2, 0.25, 0.3, 0.4, 0.5, 0.6, 0.75, 0.8, 0.9, 1.0, 1.5, 2.0, 3.0)
ROUND_ALPHA = (0.1, 0.2, 0.25, 0.5, 0.75, 1.0, 1.5, 2.0, 2.5, 3.0)
SIGN = {1: -1.0, 2: 1.0, 3: 1.0}  # M1 shortens the step (alpha1 < 0), M2 and M3 lengthen it


class _Timeout(Exception):
    pass


def _draw(rng) -> tuple[int, float, float]:
    m = int(rng.integers(1, 4))
    if rng.random() < 0.5:
        v = float(rng.choice(ROUND_VBAR))
    else:
        v = float(np.exp(rng.uniform(np.log(0.02), np.log(3.0))))
    a = float(rng.choice(ROUND_ALPHA)) if rng.random() < 0.5 else float(rng.uniform(0.0, 3.0))
    return m, v, SIGN[m] * a


def compare(m: int, v: float, a: float, nx: int, n_max: int) -> list[str]:
    """The fields in which the float cell differs from the exact one."""
    kw = dict(nx=nx, n_max=n_max, band=0.05)
    got = chart.classify(m, v, a, **kw, **GEOM)
    exact = {k: Fraction(x) for k, x in GEOM.items()}
    want = chart.classify(m, Fraction(v), Fraction(a), **kw, **exact)
    return [f for f in want if f != "exact_fallback"
            and not np.array_equal(np.asarray(got[f]), np.asarray(want[f]))]  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=600.0, help="how long to scan (600)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--nx", type=int, default=201)
    ap.add_argument("--n-max", type=int, default=60)
    ap.add_argument("--timeout", type=int, default=20, help="seconds a cell may take (20)")
    args = ap.parse_args()

    def alarm(*_):
        raise _Timeout

    signal.signal(signal.SIGALRM, alarm)
    rng = np.random.default_rng(args.seed)
    t0, n, slow, bad = time.time(), 0, 0, 0
    while time.time() - t0 < args.seconds:
        m, v, a = _draw(rng)
        if a == 0.0:
            continue
        signal.alarm(args.timeout)
        try:
            fields = compare(m, v, a, args.nx, args.n_max)
        except _Timeout:
            slow += 1
            continue
        except Exception as e:  # a crash: the finding itself
            print(f"CRASH M{m} ({v!r}, {a!r}): {type(e).__name__}: {e}", flush=True)
            bad += 1
            continue
        finally:
            signal.alarm(0)
        n += 1
        if fields:
            bad += 1
            print(f"MISMATCH M{m} ({v!r}, {a!r}): {', '.join(fields)}", flush=True)
        if n % 50 == 0:
            print(f"{n} cells compared, {slow} over {args.timeout} s, {time.time() - t0:.0f} s",
                  flush=True)  # fmt: skip
    print(
        f"{n} cells compared (nx {args.nx}, n_max {args.n_max}), {bad} mismatches or "
        f"crashes, {slow} cells over {args.timeout} s skipped, {time.time() - t0:.0f} s"
    )


if __name__ == "__main__":
    main()
