"""The paper's closed forms, each with its equation number and the domain where it holds.

These are transcriptions, kept apart from ``legjax.theory`` (which computes the same objects
exactly for any parameters) so that tests can hold one against the other. Sect. 3's formulas
(eqs. 8-11) substitute IAEP = 1, IPEP = -1 (D = 2); the parameter-chart boundaries keep
IAEP, IPEP (through D) and c symbolic where the paper does.

Misprints (``docs/theory.md``, corrections 1-11) are handled in two ways, function by function:

- Corrected by default, ``as_printed=True`` gives the printed form: ``eq9_sigma_r_star``
  (correction 1), ``phi_p_star`` (2), ``discussion_phase`` (3).
- Returned as printed, the correction named in the docstring: the multiple-stepping entry of
  ``m2_region_boundaries`` (4: the exact boundary is D - IAEP c/(vbar+1)),
  ``m2_iteration_boundary`` and ``m2_max_steps`` (5: off by one), the region II entry of
  ``m1_thin_boundaries`` (10: the sign). These are the paper's curves as drawn, kept so that
  a test can show where they fail.

Every other function is the paper's form, which the exact maps confirm. The misprints are
reproduced in exact rational arithmetic against ``legjax.theory`` by
``tests/theory/test_returnmap.py::test_eq9_misprint_reproduced_in_rationals``,
``tests/theory/test_returnmap.py::test_phi_p_star_misprint``,
``tests/theory/test_returnmap.py::test_discussion_phase_misprint_is_the_rising_edge_phase``,
``tests/theory/test_returnmap.py::test_m2_multiple_stepping_boundary_sign_misprint``,
``tests/theory/test_returnmap.py::test_m2_iteration_boundaries_are_offset_by_one``,
``tests/test_reproduction.py::test_m1_region_ii_thin_boundaries_and_the_sign_misprint`` and
``tests/test_reproduction.py::test_m2_thin_boundaries`` (11: the piece counts, not a curve);
``tests/theory/test_paper.py::test_paper_module_cites_existing_tests`` keeps this list real.
Arguments may be floats, numpy arrays (eqs. 8-11: ``x`` or ``phi``) or ``Fraction``.
"""

from __future__ import annotations

import math

import numpy as np

# ---- Mechanism 1, sect. 3 (IAEP = 1, IPEP = -1) -------------------------------------------


def eq8_domain(vbar, a1) -> bool:
    """Region II of Fig. 4A, where eq. 8 gives Sigma_r: its five pieces are ordered, i.e.
    -D/(vbar+1) <= a1 <= D(1 - 1/vbar) and vbar <= 1 (D = 2)."""
    return bool(-2 / (vbar + 1) <= a1 <= 2 * (1 - 1 / vbar) and 0 < vbar <= 1)


def eq8_sigma_r(x, vbar, a1):
    """Eq. 8: Sigma_r(x) = (x1, protracting) for M1 in region II (five pieces)."""
    x = np.asarray(x, dtype=object if _exact(vbar, a1) else float)
    b = [-1, a1 * vbar + a1 + 1, 2 * vbar + a1 - 1, 2 * vbar - 2 / vbar + 1, 2 * vbar - 1, 1]
    pieces = [
        (lambda x: x - a1 * vbar - a1, False),
        (lambda x: (-x + a1 + 1) / vbar + a1 + 1, True),
        (lambda x: x - 2 * vbar + 2 / vbar, True),
        (lambda x: -vbar * x + 2 * vbar**2 + vbar - 1, False),
        (lambda x: x, False),
    ]
    return _piecewise(x, b, pieces)


def eq9_11_domain(vbar, a1) -> bool:
    """Where eqs. 9-11 hold: Sigma_r* = Sigma_r^2 (between the first two thick gray
    boundaries, -D vbar/(vbar+1) < a1 <= -D vbar/(2(vbar+1))), the breakpoints of eq. 11
    ordered (vbar/(vbar+1) <= -a1 <= 1/(vbar+1)), inside region II (eq. 8)."""
    return bool(
        eq8_domain(vbar, a1)
        and -2 * vbar / (vbar + 1) < a1 <= -vbar / (vbar + 1)
        and vbar / (vbar + 1) <= -a1 <= 1 / (vbar + 1)
    )


def eq9_sigma_r_star(x, vbar, a1, as_printed: bool = False):
    """Eq. 9: Sigma_r* = Sigma_r^2 for M1 (nine pieces; the last six are eq. 8's).

    Misprint: the fourth piece's intercept is ``(a1+1) vbar + (a1+2) vbar^2 - 1``; the paper
    prints ``+ 1`` (``as_printed=True``).
    """
    x = np.asarray(x, dtype=object if _exact(vbar, a1) else float)
    one = 1 if as_printed else -1
    b = [
        -1, 2 * a1 * vbar + 2 * a1 + 1, a1 * vbar + 2 * vbar + 2 * a1 - 1,
        -2 / vbar + (a1 + 2) * vbar + a1 + 1, (a1 + 2) * vbar + a1 - 1, a1 * vbar + a1 + 1,
    ]  # fmt: skip
    pieces = [
        (lambda x: x - 2 * a1 * vbar - 2 * a1, False),
        (lambda x: (-x + 2 * a1 + 1) / vbar + 2 * a1 + 1, True),
        (lambda x: x + 2 / vbar - (a1 + 2) * vbar - a1, True),
        (lambda x: -vbar * x + (a1 + 1) * vbar + (a1 + 2) * vbar**2 + one, False),
        (lambda x: x - a1 * vbar - a1, False),
    ]
    lo = x < a1 * vbar + a1 + 1
    x1, prot = _piecewise(np.where(lo, x, -1), b, pieces)
    s1, p1 = eq8_sigma_r(np.where(lo, 1, x), vbar, a1)
    return np.where(lo, x1, s1), np.where(lo, prot, p1)


def eq10_phi_r_star(x, vbar, a1):
    """Eq. 10: the asymptotic relative phase phi_r*(x) of M1 (five pieces)."""
    x = np.asarray(x, dtype=object if _exact(vbar, a1) else float)
    d = 2 * vbar + 2
    b = [-1, (a1 + 2) * vbar + 2 * a1 - 1, (a1 + 2) * vbar + a1 - 1, 2 * vbar + a1 - 1,
         2 * vbar - 1, 1]  # fmt: skip
    pieces = [
        (lambda x: (x - 2 * a1 * vbar - 2 * a1 + 1) / d, None),
        (lambda x: (-vbar * x + (a1 + 2) * vbar**2 + (a1 + 1) * vbar) / d, None),
        (lambda x: (x - a1 * vbar - a1 + 1) / d, None),
        (lambda x: (-vbar * x + 2 * vbar**2 + vbar) / d, None),
        (lambda x: (x + 1) / d, None),
    ]
    return _piecewise(x, b, pieces)[0]


def phi_p_star(x, vbar, as_printed: bool = False):
    """phi_p*(x) for M1 (Sigma_p is the identity, sect. 3).

    Misprint: L2 protracting at x at the sender's onset began protracting (x + 1)/v_p
    earlier, so phi_p* = 1 - vbar (x + 1)/(2 vbar + 2); the paper prints (x + 1)/(2 vbar + 2).
    The two agree only at x = -1 (phase 0) and x = 1.
    """
    x = np.asarray(x, dtype=object if _exact(vbar) else float)
    if as_printed:
        return (x + 1) / (2 * vbar + 2)
    return 1 - vbar * (x + 1) / (2 * vbar + 2)


def eq11_density(phi, vbar, a1):
    """Eq. 11: p(phi_r*) of M1, in the domain of ``eq9_11_domain``."""
    phi = np.asarray(phi, dtype=float)
    lo, mid, hi = vbar / (vbar + 1), -a1, 1 / (vbar + 1)
    top = vbar * (2 - a1) / (2 * vbar + 2)
    band, peak = 2 / vbar + 2 * vbar + 4, 2 / vbar + 3 * vbar + 5
    return np.select(
        [phi < lo, phi < mid, phi < hi, phi < top], [0.0, band, peak, band], default=0.0
    ).astype(float)


# ---- Parameter-chart boundaries (sects. 3-5) ------------------------------------------------


def m1_region_boundaries(vbar, D=2) -> dict[str, float]:
    """The black curves of Fig. 4A: where Sigma_r changes form."""
    return {"-D vbar": -D * vbar, "D(1-1/vbar)": D * (1 - 1 / vbar), "-D/(vbar+1)": -D / (vbar + 1)}


def m1_triple_point(D=2) -> tuple[float, float]:
    """Where the three M1 boundaries meet: ((sqrt5 - 1)/2, -D (sqrt5 - 1)/2); with D = 2 the
    paper's (0.618, 1 - sqrt5)."""
    g = (math.sqrt(5) - 1) / 2
    return g, -D * g


def m1_iteration_boundary(vbar, n: int, D=2):
    """n-th thick gray boundary of Fig. 4A: Sigma_r* = Sigma_r^n below, Sigma_r^(n+1) above."""
    return -D * vbar / (n * (vbar + 1))


def m1_max_steps(vbar, a1, D=2) -> int:
    """Iterations needed to reach Sigma_r*: ceil(-D vbar / (a1 (vbar + 1))) (end of sect. 3)."""
    return math.ceil(-D * vbar / (a1 * (vbar + 1)))


def m1_thin_boundaries(vbar, n: int, D=2) -> dict[str, float]:
    """Thin gray boundaries of Fig. 4A (number of pieces of Sigma_r*), region I and II, as
    printed. Correction 10: the first region II curve holds with a plus sign,
    +D(1 - vbar - vbar^2)/((n-1)(vbar^2 + vbar)); the printed one is positive, outside the
    chart, everywhere right of the triple point."""
    return {
        "I: -D vbar/((n-1) vbar + n)": -D * vbar / ((n - 1) * vbar + n),
        "II: -D(1-vbar-vbar^2)/((n-1)(vbar^2+vbar))": (
            -D * (1 - vbar - vbar**2) / ((n - 1) * (vbar**2 + vbar)) if n > 1 else math.nan
        ),
        "II: -D/(n(vbar+1))": -D / (n * (vbar + 1)),
    }


def m2_region_boundaries(vbar, D=2, iaep=1.0, c=0.1) -> dict[str, float]:
    """Black curves of Fig. 5A and the multiple-stepping boundary (sect. 4), as printed.
    Correction 4: multiple stepping starts at D - IAEP c/(vbar+1); the printed
    D + IAEP c/(vbar+1) lies above D, where the PEP is above the AEP."""
    return {
        "D(1-vbar)": D * (1 - vbar),
        "D(1-vbar)-IAEP c": D * (1 - vbar) - iaep * c,
        "multiple stepping D+IAEP c/(vbar+1)": D + iaep * c / (vbar + 1),
    }


def m2_iteration_boundary(vbar, n: int, iaep=1.0, c=0.1):
    """n-th thick gray boundary of Fig. 5A counting from the top, as printed:
    IAEP c/((n+1) vbar + n). Correction 5: it separates Sigma^(n+1) from Sigma^(n+2); the
    exact n-th boundary is IAEP c/(n vbar + n - 1), this formula at n - 1."""
    return iaep * c / ((n + 1) * vbar + n)


def m2_thin_boundary(vbar, n: int, iaep=1.0, c=0.1):
    """Thin gray boundaries of Fig. 5A: IAEP c/(n (vbar + 1)) (in the right places; correction
    11 is about the piece counts on either side: 2n+4 | 2n+3, printed 2n+2 | 2n+1)."""
    return iaep * c / (n * (vbar + 1))


def m2_max_steps(vbar, a2, iaep=1.0, c=0.1) -> int:
    """Steps to reach the asymptotic phase as printed: ceil((IAEP c - a2 vbar)/(a2 (vbar + 1))).
    Correction 5: the exact maps need one more (this + 1)."""
    return math.ceil((iaep * c - a2 * vbar) / (a2 * (vbar + 1)))


def m3_region_boundaries(vbar) -> dict[str, float]:
    """Black curves of Fig. 6A as printed: 2 vbar and 4 vbar/(vbar^2 + 1)."""
    return {"2 vbar": 2 * vbar, "4 vbar/(vbar^2+1)": 4 * vbar / (vbar**2 + 1)}


def discussion_phase(vbar, as_printed: bool = False):
    """Phase of an onset of L2 at the sender's switch to retraction, (D/|v_p|)/T1 (sect. 6).

    Misprint: the paper prints vbar(vbar + 1); (D/v_p)/(D/v_p + D/(vbar v_p)) = vbar/(vbar+1).
    """
    return vbar * (vbar + 1) if as_printed else vbar / (vbar + 1)


# ---- helpers --------------------------------------------------------------------------------


def _exact(*v) -> bool:
    from fractions import Fraction

    return any(isinstance(u, Fraction) for u in v)


def _piecewise(x, bounds, pieces):
    """Evaluate pieces on [bounds[i], bounds[i+1]) (the last closed); NaN outside."""
    x = np.asarray(x)
    val = np.full(x.shape, np.nan, dtype=x.dtype if x.dtype == object else float)
    prot = np.zeros(x.shape, bool)
    for i, (f, color) in enumerate(pieces):
        lo, hi = bounds[i], bounds[i + 1]
        sel = (x >= lo) & ((x < hi) if i < len(pieces) - 1 else (x <= hi))
        sel = np.asarray(sel, bool)
        if np.any(sel):
            val[sel] = [f(v) for v in x[sel]] if x.dtype == object else f(x[sel])
            prot[sel] = bool(color)
    return val, prot
