"""How far the computed chart edges lie from the paper's closed-form boundaries (Figs. 4A-6A).

``curves(mechanism, ...)`` lists every closed-form boundary of a mechanism as a ``Curve``: the
paper's (``source="paper"``, the formulas of ``legjax.theory.paper``, as printed or as corrected
there) and the exact counterparts found by this comparison (``source="derived"``: the
sign-corrected M1 thin boundary, the M2 iteration boundaries as they are, the vertical M1
boundary below the triple point, the M2 multiple-stepping band). Each curve carries the chart
field it is about (``signature`` for the black region boundaries, ``iterations`` for the
thick gray ones, ``pieces`` = pieces of Sigma_r* for the thin gray ones, ``multiple_stepping``),
its domain (where the paper draws it) and, where the paper says so, the values of that field
below and above it (``claim``).

``agreement(ds)`` measures each curve against a chart Dataset of ``legjax.theory.chart.run_chart``:
it samples the curve about every cell along its length (in grid-index units, so steep and
vertical curves count the same way as flat ones), finds the nearest place where the field
changes between two neighbouring cells (an *edge*, at the midpoint between the two cells) and
reports the median and max offset in cells, the fraction of samples with an edge within
``tol`` cells, the most common transition found there (field value below | above) and how
often it is the claimed one. Edges of a field farther than ``tol`` from every listed (paper)
curve of the fields it may change across are grouped into connected components and reported
as boundaries the paper does not list, each with the derived curve that explains it, if any.
``render(rows)`` formats the rows as a text table (``docs/chart.md``).
"""

from __future__ import annotations

import dataclasses
import math
from collections import Counter
from collections.abc import Callable

import numpy as np

from legjax.theory import paper

GOLDEN = (math.sqrt(5) - 1) / 2  # vbar of the M1 triple point
FIELDS = ("signature", "iterations", "pieces", "multiple_stepping")
# the fields that may change across a curve of each family (for "unlisted" edges: an edge of
# the pieces field on an iteration boundary is listed; one on no listed curve is not)
_CHANGES = {
    "signature": ("region",),
    "iterations": ("region", "iteration"),
    "pieces": ("region", "iteration", "pieces"),
    "multiple_stepping": ("multiple_stepping",),
}


@dataclasses.dataclass(frozen=True)
class Curve:
    """One closed-form boundary alpha = f(vbar) (or the vertical line vbar = ``vertical``).

    family: "region" (black), "iteration" (thick gray), "pieces" (thin gray) or
    "multiple_stepping"; field: the chart field it separates; source: "paper" or "derived";
    n: index in its infinite family (None for single curves); domain(vbar, alpha) -> bool:
    where it is drawn and measured; claim: (field value below, above) where the paper states
    it; note: how the formula relates to the paper.
    """

    name: str
    family: str
    field: str
    source: str
    f: Callable[[np.ndarray], np.ndarray] | None
    domain: Callable[[np.ndarray, np.ndarray], np.ndarray]
    n: int | None = None
    vertical: float | None = None
    claim: tuple[int, int] | None = None
    note: str = ""

    def points(self, vrange, arange, num: int = 4000) -> tuple[np.ndarray, np.ndarray]:
        """(vbar, alpha) along the curve inside ``vrange`` x ``arange`` and its domain, NaN
        where it leaves them (so a plotted line breaks there)."""
        (v0, v1), (a0, a1) = sorted(vrange), sorted(arange)
        if self.vertical is not None:
            a = np.linspace(a0, a1, num)
            v = np.full_like(a, self.vertical)
        else:
            v = np.linspace(v0, v1, num)
            with np.errstate(all="ignore"):
                a = np.asarray(self.f(v), float) * np.ones_like(v)
        with np.errstate(invalid="ignore"):
            ok = np.isfinite(a) & (v >= v0) & (v <= v1) & (a >= a0) & (a <= a1)
            ok &= np.asarray(self.domain(v, np.where(ok, a, 0.0)), bool)
        return np.where(ok, v, np.nan), np.where(ok, a, np.nan)


def _always(v, a):
    return np.ones(np.shape(v), bool)


def curves(mechanism: int, *, iaep=1.0, ipep=-1.0, c=0.1, n_iter: int = 6, n_thin: int = 5,
           derived: bool = True) -> list[Curve]:  # fmt: skip
    """Every closed-form boundary of ``mechanism`` with its domain (see the module docstring);
    infinite families up to ``n_iter`` (thick gray) and ``n_thin`` (thin gray)."""
    D = abs(iaep - ipep)
    out: list[Curve] = []
    if mechanism == 1:
        out += _m1(D, n_iter, n_thin, derived)
    elif mechanism == 2:
        out += _m2(D, iaep, c, n_iter, n_thin, derived)
    elif mechanism == 3:
        out += _m3(D, derived)
    else:
        raise ValueError(f"mechanism must be 1, 2 or 3, got {mechanism!r}")
    if derived:
        out.append(Curve("vbar = 1", "region", "signature", "derived", None, _always,
                         vertical=1.0, note="equal speeds: the continuum of fixed points "
                         "[IPEP + D vbar, IAEP] shrinks to the IAEP"))  # fmt: skip
    return out


def _m1(D, n_iter, n_thin, derived) -> list[Curve]:
    g = GOLDEN
    rb = paper.m1_region_boundaries

    def region_i(v, a):  # above -D v (left of the triple point) and D(1 - 1/v) (right)
        with np.errstate(divide="ignore"):
            return (a > -D * v) & ((v <= g) | (a > D * (1 - 1 / v)))

    def region_ii(v, a):  # eq. 8's domain (right of the triple point)
        with np.errstate(divide="ignore"):
            return (v > g) & (v <= 1) & (a > -D / (v + 1)) & (a < D * (1 - 1 / v))

    out = [
        Curve("-D vbar", "region", "signature", "paper", lambda v: rb(v, D)["-D vbar"],
              lambda v, a: v <= 1),
        Curve("D(1-1/vbar)", "region", "signature", "paper",
              lambda v: rb(v, D)["D(1-1/vbar)"], lambda v, a: (v >= g) & (v <= 1),
              note="right of the triple point only"),
        Curve("-D/(vbar+1)", "region", "signature", "paper",
              lambda v: rb(v, D)["-D/(vbar+1)"], lambda v, a: (v >= g) & (v <= 1),
              note="right of the triple point only"),
    ]  # fmt: skip
    for n in range(1, n_iter + 1):
        out.append(Curve(f"-D vbar/(n(vbar+1)) n={n}", "iteration", "iterations", "paper",
                         lambda v, n=n: paper.m1_iteration_boundary(v, n, D), _always, n=n,
                         claim=(n, n + 1)))  # fmt: skip
    k_i, k_ii, k_iii = list(paper.m1_thin_boundaries(0.5, 2, D))  # I, II (1-v-v^2), II -D/..
    for n in range(2, n_thin + 1):
        thin = [
            (k_i, k_i, region_i, (2 * n, 2 * n + 1), ""),
            (k_ii, k_ii, region_ii, (4 * n - 2, 4 * n - 1),
             "as printed: alpha > 0 wherever vbar > (sqrt5-1)/2, i.e. never in region II"),
            ("II: -D vbar/((n-1) vbar + n)", k_i, region_ii, (4 * n - 1, 4 * n), ""),
            (k_iii, k_iii, region_ii, (4 * n, 4 * n + 1), ""),
        ]  # fmt: skip
        for name, k, dom, claim, note in thin:
            out.append(Curve(f"{name} n={n}", "pieces", "pieces", "paper",
                             lambda v, n=n, k=k: paper.m1_thin_boundaries(v, n, D)[k], dom,
                             n=n, claim=claim, note=note))  # fmt: skip
    if derived:
        out.append(Curve("vbar = (sqrt5-1)/2 below the triple point", "region", "signature",
                         "derived", None, lambda v, a: a <= -D * g, vertical=g,
                         note="Sigma_r's piece s2:p starts at 2v - 2/v + 1 = IPEP"))  # fmt: skip
        for n in range(2, n_thin + 1):
            out.append(Curve(
                f"II: +D(1-vbar-vbar^2)/((n-1)(vbar^2+vbar)) n={n}", "pieces", "pieces",
                "derived", lambda v, n=n: D * (1 - v - v**2) / ((n - 1) * (v**2 + v)),
                region_ii, n=n, claim=(4 * n - 2, 4 * n - 1),
                note="the printed II formula with its sign corrected"))  # fmt: skip
    return out


def _m2(D, iaep, c, n_iter, n_thin, derived) -> list[Curve]:
    rb = paper.m2_region_boundaries

    def region_iii(v, a):  # "infinite sequences of boundaries in region III" (Fig. 5)
        return a < D * (1 - v) - iaep * c

    ms = "multiple stepping D+IAEP c/(vbar+1)"
    out = [
        Curve("D(1-vbar)", "region", "signature", "paper",
              lambda v: rb(v, D, iaep, c)["D(1-vbar)"], _always),
        Curve("D(1-vbar)-IAEP c", "region", "signature", "paper",
              lambda v: rb(v, D, iaep, c)["D(1-vbar)-IAEP c"], _always),
        Curve("D+IAEP c/(vbar+1) (multiple stepping, as printed)", "multiple_stepping",
              "multiple_stepping", "paper", lambda v: rb(v, D, iaep, c)[ms], _always,
              claim=(0, 1), note="above D, where the PEP is above the AEP"),
    ]  # fmt: skip
    for n in range(1, n_iter + 1):
        out.append(Curve(f"IAEP c/((n+1)vbar+n) n={n}", "iteration", "iterations", "paper",
                         lambda v, n=n: paper.m2_iteration_boundary(v, n, iaep, c),
                         region_iii, n=n, claim=(n + 1, n)))  # fmt: skip
    for n in range(1, n_thin + 1):
        out.append(Curve(f"IAEP c/(n(vbar+1)) n={n}", "pieces", "pieces", "paper",
                         lambda v, n=n: paper.m2_thin_boundary(v, n, iaep, c), region_iii,
                         n=n, claim=(2 * n + 2, 2 * n + 1)))  # fmt: skip
    if derived:
        out += [
            Curve("D-IAEP c/(vbar+1) (sign corrected)", "multiple_stepping",
                  "multiple_stepping", "derived", lambda v: D - iaep * c / (v + 1), _always,
                  claim=(0, 1), note="bouncing inside the M2 window (docs/theory.md, 4)"),
            Curve("D-IAEP c (two onsets in a cycle)", "multiple_stepping",
                  "multiple_stepping", "derived", lambda v: D - iaep * c + 0 * v, _always,
                  claim=(0, 1)),
            Curve("D (PEP above AEP: chatter)", "multiple_stepping", "multiple_stepping",
                  "derived", lambda v: D + 0 * v, _always, claim=(1, 0)),
            Curve("D (PEP above AEP: chatter), signature", "region", "signature", "derived",
                  lambda v: D + 0 * v, _always),
            Curve("vbar = IAEP c/D above D", "region", "signature", "derived", None,
                  lambda v, a: a > D, vertical=iaep * c / D,
                  note="the M2 window IAEP c/|v_r| lasts as long as L1's protraction D/v_p"),
        ]  # fmt: skip
        for k in range(1, n_iter + 1):
            out.append(
                Curve(
                    f"D-IAEP c/(k(vbar+1)) k={k}",
                    "region",
                    "signature",
                    "derived",
                    lambda v, k=k: D - iaep * c / (k * (v + 1)),
                    _always,
                    n=k,
                    note="k bounces between the top of M2 and the IAEP fit into "
                    "the M2 window (k = 1: the sign-corrected printed boundary)",
                )
            )
        for n in range(1, n_iter + 1):
            out.append(Curve(f"IAEP c/(n vbar+n-1) n={n}", "iteration", "iterations",
                             "derived", lambda v, n=n: iaep * c / (n * v + n - 1), region_iii,
                             n=n, claim=(n + 1, n),
                             note="= the printed (n-1)-th; n=1: IAEP c/vbar"))  # fmt: skip
    return out


def _m3(D, derived) -> list[Curve]:
    rb = paper.m3_region_boundaries
    out = [
        Curve("2 vbar", "region", "signature", "paper", lambda v: rb(v)["2 vbar"], _always),
        Curve("4 vbar/(vbar^2+1)", "region", "signature", "paper",
              lambda v: rb(v)["4 vbar/(vbar^2+1)"], _always),
    ]  # fmt: skip
    if derived:
        out.append(Curve("D (PEP above AEP: chatter)", "region", "signature", "derived",
                         lambda v: D + 0 * v, _always))  # fmt: skip
    return out


def unanalysed(mechanism: int, vbar, alpha, *, iaep=1.0, ipep=-1.0, c=0.1) -> np.ndarray:
    """Where the paper says it does not analyse the chart: M2 above D - IAEP c (multiple
    stepping and, above D, chatter), M3 above 2 vbar (regions II and III, dark gray)."""
    D = abs(iaep - ipep)
    vbar, alpha = np.broadcast_arrays(np.asarray(vbar, float), np.asarray(alpha, float))
    if mechanism == 2:
        return alpha >= D - iaep * c
    if mechanism == 3:
        return alpha > 2 * vbar
    return np.zeros(vbar.shape, bool)


# ---- fields of a chart ----------------------------------------------------------------------


def region_labels(ds) -> tuple[np.ndarray, list[str]]:
    """(vbar, alpha) int labels of the regions (``signature``) and their signature strings."""
    names = [str(s) for s in ds["signatures"].values]
    lab = ds["signature"].transpose("vbar", "alpha").values
    return lab.astype(np.int32), names


def fields(ds) -> dict[str, np.ndarray]:
    """The (vbar, alpha) arrays the curves are measured against."""
    t = ds.transpose("vbar", "alpha", ...)
    return {
        "signature": region_labels(ds)[0],
        "iterations": t["iterations"].values.astype(np.int64),
        "pieces": t["pieces_asymptotic"].sel(start="retraction").values.astype(np.int64),
        "multiple_stepping": t["multiple_stepping"].values.astype(np.int64),
        "status": t["status"].values.astype(np.int64),
    }


def edges(field: np.ndarray):
    """Every place where ``field`` changes between neighbouring cells.

    Returns ``xy`` (k, 2) in grid-index units (vbar index, alpha index) at the midpoint of
    the two cells, ``lo``/``hi`` (k,) the values on the lower / higher side and ``along``
    (k,) True where the two cells are neighbours in alpha (same vbar column).
    """
    f = np.asarray(field)
    i, j = np.nonzero(f[:, 1:] != f[:, :-1])  # neighbours in alpha
    k, m = np.nonzero(f[1:, :] != f[:-1, :])  # neighbours in vbar
    xy = np.concatenate([np.stack([i, j + 0.5], 1), np.stack([k + 0.5, m], 1)]).astype(float)
    lo = np.concatenate([f[i, j], f[k, m]])
    hi = np.concatenate([f[i, j + 1], f[k + 1, m]])
    along = np.concatenate([np.ones(len(i), bool), np.zeros(len(k), bool)])
    return xy.reshape(-1, 2), lo, hi, along


def _to_index(coord: np.ndarray, values: np.ndarray) -> np.ndarray:
    return np.interp(values, coord, np.arange(len(coord), dtype=float), left=np.nan,
                     right=np.nan)  # fmt: skip


def _samples(curve: Curve, vb: np.ndarray, al: np.ndarray, step: float = 1.0) -> np.ndarray:
    """Points along ``curve`` about ``step`` cells apart, (k, 2) in grid-index units."""
    num = 60 * max(len(vb), len(al))
    v, a = curve.points((vb[0], vb[-1]), (al[0], al[-1]), num=num)
    x, y = _to_index(vb, v), _to_index(al, a)
    ok = np.isfinite(x) & np.isfinite(y)
    out = []
    for run in np.split(np.arange(len(x)), np.flatnonzero(np.diff(ok.astype(int)) != 0) + 1):
        run = run[ok[run]]
        if len(run) == 0:
            continue
        p = np.stack([x[run], y[run]], 1)
        s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(p, axis=0).T))])
        at = np.arange(0.0, s[-1] + 1e-9, step) if s[-1] > 0 else np.array([0.0])
        out.append(np.stack([np.interp(at, s, p[:, 0]), np.interp(at, s, p[:, 1])], 1))
    return np.concatenate(out) if out else np.zeros((0, 2))


def _geom(ds) -> dict:
    return {k: float(ds.attrs.get(k, d)) for k, d in
            (("iaep", 1.0), ("ipep", -1.0), ("c", 0.1))}  # fmt: skip


def agreement(ds, *, tol: float = 2.0, n_iter: int = 6, n_thin: int = 5, min_size: int = 4,
              curve_list: list[Curve] | None = None) -> list[dict]:  # fmt: skip
    """Measure every closed-form boundary of the chart's mechanism against ``ds``.

    Returns a list of row dicts. Curve rows (``kind`` "paper" / "derived"): ``name``,
    ``family``, ``field``, ``n``, ``samples`` (points along the curve inside the chart and
    its domain, about one per cell), ``median`` / ``max`` (offset in cells to the nearest
    edge of ``field``), ``within`` (fraction of samples with an edge within ``tol`` cells),
    ``found`` (within >= 0.5), ``transition`` (most common "below|above" values of the field
    at those edges; for ``signature`` the number of distinct region pairs), ``claim`` and
    ``claim_frac`` (fraction of those edges showing the paper's transition), ``note``.
    Rows of ``kind`` "unlisted":
    edges of a field farther than ``tol`` from every paper curve that may bound it (only for
    fields the paper gives boundaries of), attributed edge by edge to the nearest derived
    curve within ``tol`` (``explained_by``) or else grouped into connected components;
    ``edges``, their vbar / alpha range, ``transition``, ``unanalysed`` (fraction inside the
    zone the paper does not analyse, ``unanalysed()``), ``pairs`` (the two cells beside each
    edge, as (vbar, alpha) indices). Components under ``min_size`` edges are summed in a
    "specks" row.
    """
    from scipy.spatial import cKDTree

    ds = ds.sortby("vbar").sortby("alpha")
    mech = int(ds.attrs.get("mechanism", 1))
    geom = _geom(ds)
    vb, al = ds["vbar"].values.astype(float), ds["alpha"].values.astype(float)
    fl = fields(ds)
    cl = curve_list if curve_list is not None else curves(mech, **geom, n_iter=n_iter,
                                                          n_thin=n_thin)  # fmt: skip
    ed = {name: edges(fl[name]) for name in FIELDS}
    trees = {name: cKDTree(e[0]) if len(e[0]) else None for name, e in ed.items()}
    rows: list[dict] = []
    for cv in cl:
        pts = _samples(cv, vb, al)
        row = dict(kind=cv.source, mechanism=mech, name=cv.name, family=cv.family,
                   field=cv.field, n=cv.n, samples=len(pts), median=math.nan, max=math.nan,
                   within=0.0, found=False, transition="", claim=_fmt(cv.claim),
                   claim_frac=math.nan, note=cv.note)  # fmt: skip
        xy, lo, hi, along = ed[cv.field]
        tree = trees[cv.field]
        if len(pts) and tree is not None:
            d, k = tree.query(pts)
            near = d <= tol
            row.update(median=float(np.median(d)), max=float(np.max(d)),
                       within=float(np.mean(near)))  # fmt: skip
            row["found"] = row["within"] >= 0.5
            kk = k[near]
            pick = kk[along[kk]] if 2 * along[kk].sum() >= len(kk) else kk[~along[kk]]
            if len(pick):
                pairs = Counter((int(lo[q]), int(hi[q])) for q in pick)
                if cv.field == "signature":
                    row["transition"] = f"{len(pairs)} pairs"
                else:
                    row["transition"] = _fmt(pairs.most_common(1)[0][0])
                flat = kk[along[kk]]  # the claim is about below | above: alpha neighbours
                if cv.claim is not None and len(flat):
                    hits = sum((int(lo[q]), int(hi[q])) == tuple(cv.claim) for q in flat)
                    row["claim_frac"] = hits / len(flat)
        elif not len(pts):
            row["note"] = (cv.note + "; " if cv.note else "") + "not inside this chart"
        rows.append(row)
    rows += _unlisted(ds, mech, geom, vb, al, ed, cl, tol, min_size)
    return rows


def _fmt(pair) -> str:
    return "" if pair is None else f"{pair[0]}|{pair[1]}"


def _unlisted(ds, mech, geom, vb, al, ed, cl, tol, min_size) -> list[dict]:
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    samples = {id(cv): _samples(cv, vb, al, step=0.5) for cv in cl}
    own = {"signature": "region", "iterations": "iteration", "pieces": "pieces",
           "multiple_stepping": "multiple_stepping"}  # fmt: skip
    rows = []
    for name in FIELDS:
        xy, lo, hi, along = ed[name]
        if not len(xy) or not any(cv.source == "paper" and cv.family == own[name] for cv in cl):
            continue  # the paper gives no boundary of this field for this mechanism
        fams = _CHANGES[name]
        listed = [samples[id(cv)] for cv in cl if cv.source == "paper" and cv.family in fams]
        if name in ("iterations", "pieces"):  # every n of the infinite families, not n <= 6
            extra = curves(mech, **geom, n_iter=400, n_thin=400, derived=False)
            listed += [_samples(cv, vb, al, step=0.5) for cv in extra
                       if cv.family in ("iteration", "pieces")]  # fmt: skip
        listed = [p for p in listed if len(p)]
        d = cKDTree(np.concatenate(listed)).query(xy)[0] if listed else np.full(len(xy), np.inf)
        far = np.flatnonzero(d > tol)
        if not len(far):
            continue
        # attribute what a derived curve explains, edge by edge (nearest derived curve)
        derived = [(cv, samples[id(cv)]) for cv in cl
                   if cv.source == "derived" and cv.family in fams]  # fmt: skip
        derived = [(cv, p) for cv, p in derived if len(p)]
        best = np.full(len(far), -1)
        if derived:
            dist = np.stack([cKDTree(p).query(xy[far])[0] for _, p in derived])
            k = np.argmin(dist, axis=0)
            best = np.where(dist[k, np.arange(len(far))] <= tol, k, -1)
        for q, (cv, _) in enumerate(derived):
            members = far[best == q]
            if len(members):
                rows.append(_unlisted_row(mech, name, members, xy, lo, hi, vb, al, geom,
                                          explained_by=cv.name))  # fmt: skip
        rest = far[best < 0]
        if not len(rest):
            continue
        # edges within 2 tol + 1 cells belong together (bridging the gaps cut out around
        # listed curves that cross a group)
        near = cKDTree(xy[rest]).query_pairs(2 * tol + 1, output_type="ndarray")
        pairs = near.reshape(-1, 2)
        graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])),
                           shape=(len(rest), len(rest)))  # fmt: skip
        ncomp, comp = connected_components(graph, directed=False)
        specks = [0, 0]
        for q in range(ncomp):
            members = rest[comp == q]
            if len(members) < min_size:
                specks[0] += 1
                specks[1] += len(members)
                continue
            rows.append(_unlisted_row(mech, name, members, xy, lo, hi, vb, al, geom))
        if specks[0]:
            rows.append(dict(kind="specks", mechanism=mech, field=name, components=specks[0],
                             edges=specks[1], min_size=min_size))  # fmt: skip
    return rows


def _unlisted_row(mech, name, members, xy, lo, hi, vb, al, geom, explained_by="") -> dict:
    p = xy[members]
    v = np.interp(p[:, 0], np.arange(len(vb)), vb)
    a = np.interp(p[:, 1], np.arange(len(al)), al)
    pr = Counter((int(lo[m]), int(hi[m])) for m in members)
    tr = f"{len(pr)} pairs" if name == "signature" else _fmt(pr.most_common(1)[0][0])
    # the two cells on either side of each edge, as (vbar, alpha) index pairs
    pairs = [((int(np.floor(x)), int(np.floor(y))), (int(np.ceil(x)), int(np.ceil(y))))
             for x, y in p]  # fmt: skip
    return dict(kind="unlisted", mechanism=mech, field=name, edges=len(members),
                vbar=(float(v.min()), float(v.max())), alpha=(float(a.min()), float(a.max())),
                transition=tr, explained_by=explained_by,
                unanalysed=float(np.mean(unanalysed(mech, v, a, **geom))),
                pairs=pairs)  # fmt: skip


def render(rows: list[dict]) -> str:
    """A text table of ``agreement`` rows: one line per curve, then the unlisted edges."""
    lines = []
    head = (f"{'source':7} {'field':10} {'boundary':52} {'pts':>4} {'med':>5} {'max':>6} "
            f"{'<=2':>5} {'found':5} {'transition':>11} {'claim':>7} {'claim%':>6}")  # fmt: skip
    curve_rows = [r for r in rows if r["kind"] in ("paper", "derived")]
    if curve_rows:
        lines += [f"M{curve_rows[0]['mechanism']}: closed-form boundaries against the chart "
                  "(offsets in grid cells)", head, "-" * len(head)]  # fmt: skip
    for r in curve_rows:
        cf = "" if math.isnan(r["claim_frac"]) else f"{100 * r['claim_frac']:.0f}"
        med = "" if math.isnan(r["median"]) else f"{r['median']:.2f}"
        mx = "" if math.isnan(r["max"]) else f"{r['max']:.1f}"
        lines.append(f"{r['kind']:7} {r['field'][:10]:10} {r['name'][:52]:52} {r['samples']:4d} "
                     f"{med:>5} {mx:>6} {r['within']:5.2f} {'yes' if r['found'] else 'no':5} "
                     f"{r['transition'][:11]:>11} {r['claim']:>7} {cf:>6}")  # fmt: skip
        if r["note"]:
            lines.append(f"{'':19}({r['note']})")
    other = [r for r in rows if r["kind"] in ("unlisted", "specks")]
    if other:
        lines += ["", "edges far from every listed boundary of their field:"]
    for r in other:
        if r["kind"] == "specks":
            lines.append(f"  {r['field']:17} {r['components']} specks (< {r['min_size']} edges "
                         f"each), {r['edges']} edges")  # fmt: skip
            continue
        (v0, v1), (a0, a1) = r["vbar"], r["alpha"]
        why = f"explained by {r['explained_by']}" if r["explained_by"] else "not explained"
        lines.append(f"  {r['field']:17} {r['edges']:5d} edges, vbar {v0:.3f}..{v1:.3f}, "
                     f"alpha {a0:.3f}..{a1:.3f}, {r['transition']}, {why}, "
                     f"{100 * r['unanalysed']:.0f}% in the unanalysed zone")  # fmt: skip
    return "\n".join(lines)
