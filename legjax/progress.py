"""Progress of long runs as log lines: for a stderr that is no terminal (a batch job's log,
where a bar's every redraw would pile up) and for the hours-long charts of ``legjax
reproduce``. Imports nothing of legjax: every layer may use it."""

from __future__ import annotations

import logging
import time
from collections.abc import Callable

log = logging.getLogger("legjax")
EVERY_S = 60.0  # at most one line this often


def throttled(unit: str, desc: str) -> Callable[[int, int], None]:
    """A ``progress(done, total)`` callback that logs (INFO, the ``legjax`` logger) at most
    one line every ``EVERY_S`` seconds: done / total, the time elapsed since the callback was
    made and the time left at the rate so far. Nothing at the end (its caller reports that)."""
    t0 = time.monotonic()
    last = [t0]

    def progress(done: int, total: int) -> None:
        now = time.monotonic()
        if now - last[0] < EVERY_S or done >= total or done <= 0:
            return
        last[0], spent = now, now - t0
        left = spent * (total - done) / done
        log.info(
            "%s: %d/%d %ss (%.0f%%), %s elapsed, about %s left",
            desc,
            done,
            total,
            unit,
            100 * done / total,
            duration(spent),
            duration(left),
        )

    return progress


def duration(s: float) -> str:
    """Seconds as "42 s", "12 min" or "2.5 h"."""
    return f"{s:.0f} s" if s < 90 else f"{s / 60:.0f} min" if s < 5400 else f"{s / 3600:.1f} h"
