"""``cycle._fl``: an exact rational as a guarded float whose bound covers its rounding, at
both ends of the float range. The reference is rational arithmetic: ``|Fraction(v) - q| <=
e`` for the returned ``Fl(v, e)``, and the order of q against floats."""

import math
from fractions import Fraction as F

from legjax.theory.cycle import Fl, Undecided, _fl

SUB = F(2) ** -1074  # the smallest subnormal float64


def test_a_rational_below_the_normal_range_gets_a_bound_that_covers_its_rounding():
    """Bug caught: below the normal range the rounding error (up to half the smallest
    subnormal) was bounded relatively, so 2**-1080 became Fl(0.0, 0.0), an exact zero whose
    comparisons (``> 0``: False) are not those of the rational (True), and 0.75 * 2**-1074
    became Fl(2**-1074, 0.0), exact while 0.25 * 2**-1074 off."""
    tiny = (F(1, 10**400), F(2) ** -1080, SUB / 3, -SUB / 3, SUB * F(3, 4), SUB * F(5, 3),
            -SUB * F(1001, 7), F(2) ** -1022 * F(4, 3), F(2) ** -1000 / 3)  # fmt: skip
    for q in (*tiny, F(1, 3), F(-22, 7), F(10**300, 3)):
        f = _fl(q)
        assert abs(F(f.v) - q) <= F(f.e), (q, f)
    for q in tiny[:2]:  # nonzero: never an exact zero
        f = _fl(q)
        assert f.e > 0.0
        try:
            assert f > 0.0
        except Undecided:
            pass  # too close to call: the exact computation decides
    assert _fl(F(3, 2**1076)).e > 0.0
    # exact values keep their zero bound, in and below the normal range
    for q in (SUB, F(2) ** -1022, F(0), F(5, 8), F(-3, 2**1070)):
        f = _fl(q)
        assert F(f.v) == q and f.e == 0.0, q


def test_a_rational_just_inside_and_beyond_the_float_range():
    """Bug caught (3757cc5's edge): q rounding to the largest float must stay finite with a
    bound covering its rounding; q from the rounding boundary 2**1024 - 2**970 up is the
    infinity of its sign (Python's division raises there), ordered as q against floats."""
    top = F(2) ** 1024 - F(2) ** 970  # halfway between the largest float and 2**1024
    below = _fl(top - 1)
    assert below.v == 1.7976931348623157e308 and abs(F(below.v) - (top - 1)) <= F(below.e)
    for q in (top, -top, top * 3):
        f = _fl(q)
        assert math.isinf(f.v) and (f.v > 0) == (q > 0) and f.e == 0.0
        assert (Fl(1.7976931348623157e308) < f) == (F(1.7976931348623157e308) < q)
