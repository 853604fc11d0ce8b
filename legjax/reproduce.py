"""Reproduce the paper's figures end to end: every panel from a config in ``configs/``.

``reproduce(out_dir, quick=False)`` regenerates Fig. 2 (L1, L2, R1, R2, R3), Fig. 3 A-E,
Figs. 4-6 A (charts), B1/C1 (Euler simulations, the paper's protocol) and B2/C2 (exact
theory), Fig. 6A's two-cycle and "apparently chaotic" samples and the phase-compression
landscapes of the three charts (``legjax.plot.chart.plot_compression``), as PNG files named after
the panels (``fig4_B1.png``, ...). ``quick`` runs every panel on reduced grids (CI); the full
run uses the shipped configs as they are (``docs/reproduction.md`` gives its wall time).
``legjax reproduce [--quick] [-o DIR]`` and ``experiments/reproduce_paper.py`` call it.
``reproduce(out_dir, beyond=True)`` (``legjax reproduce --beyond``) draws instead the panels of
``docs/beyond.md`` (combined one-way mechanisms on a pair, ``legjax.theory.combined``; the
hexapod's and the two-way pairs' phase states, ``legjax.theory.netmap``).
``gallery(out_dir)`` (``legjax reproduce --gallery``) writes exactly the images the README
shows (``GALLERY``) into ``docs/img/``.
"""

from __future__ import annotations

import logging
import shutil
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

log = logging.getLogger("legjax")
CONFIGS = Path(__file__).resolve().parent.parent / "configs"
# (figure, panel letter of the simulated / theoretical density, config, start) per Fig. 4-6
DENSITIES = {
    4: [("B", "fig4b", "retraction"), ("C", "fig4c", "retraction")],
    5: [("B", "fig5", "protraction"), ("C", "fig5", "retraction")],
    6: [("B", "fig6", "protraction"), ("C", "fig6", "retraction")],
}
QUICK_SWEEP = ["sweep.vbar.num=8", "sweep.ic.num=24"]
QUICK_CHART = ["chart.vbar.num=24", "chart.alpha.num=24", "chart.nx=201", "chart.n_max=20",
               "chart.workers=1"]  # fmt: skip
QUICK_CHART_M3 = ["chart.vbar.num=10", "chart.alpha.num=10", "chart.nx=201", "chart.n_max=30"]
TWO_CYCLE = (0.3, 1.2)  # region III point whose Sigma* is a two-cycle (legjax.theory.m3dyn)
CHAOS = (0.1, 0.5)  # the paper gives no parameters; its alpha3 and lowest speed (docs/m3.md)
DOCS_IMG = CONFIGS.parent / "docs" / "img"
# the README's gallery, in its order; its charts on 100 x 100 grids (not the configs' 400 x 400)
GALLERY = ("fig2_L2.png", "fig4_A.png", "fig4_B1_B2.png", "fig5_A.png", "fig6_chaos.png")
GALLERY_CHART = ["chart.vbar.num=100", "chart.alpha.num=100"]
# docs/beyond.md: combined one-way mechanisms on a pair. name -> (swept axes (lo, hi), fixed
# parameters, point to mark); the paper's strengths a1 = -0.6 (Fig. 4B), a2 = 0.25 (Fig. 5),
# a3 = 0.5 (Fig. 6)
BEYOND = {
    "beyond_a1a2_v05": ({"alpha1": (-2.0, 0.0), "alpha2": (0.0, 2.0)}, {"vbar": 0.5},
                        (-0.6, 0.25)),
    "beyond_a1a2_v09": ({"alpha1": (-2.0, 0.0), "alpha2": (0.0, 2.0)}, {"vbar": 0.9},
                        (-0.6, 0.25)),
    "beyond_vbar_a1": ({"vbar": (0.05, 1.0), "alpha1": (-2.0, 0.0)}, {"alpha2": 0.25}, None),
    "beyond_vbar_a3": ({"vbar": (0.05, 1.0), "alpha3": (0.0, 2.0)},
                       {"alpha1": -0.6, "alpha2": 0.25}, None),
}  # fmt: skip
# quick -> (points per chart axis, speeds of the profiles, nx and n_max of combined.chart)
BEYOND_GRID = {False: (41, 96, dict(nx=201, n_max=400)), True: (8, 12, dict(nx=41, n_max=200))}
# docs/beyond.md, networks (legjax.theory.netmap.sweep): quick -> Fig. 2 phase states (speeds:
# None = every other speed of configs/fig2.toml's grid in [0.7, 0.95] plus 0.9; starts) and
# the two-way pairs' grid (speeds, alpha factors, starts per cell)
BEYOND_NET = {
    False: dict(fig2=(None, 30), two_way=((0.2, 0.4, 0.6, 0.8, 1.0),
                                          (-1.0, -0.5, -0.25, 0.25, 0.5, 1.0, 1.5), 20)),
    True: dict(fig2=((0.761, 0.816, 0.927), 8), two_way=((0.4, 0.8), (-0.5, 0.5), 6)),
}  # fmt: skip
TWO_WAY = {  # config -> (panel title, what its sweep.alpha factor is)
    "two_way_pair": ("M3 <-> M3 (two_way_pair.toml)", r"$\alpha_3$ both ways (position units)"),
    "two_way_mixed": ("M1 -0.6 + M2 0.25 forward, M3 backward (two_way_mixed.toml)",
                      r"backward $\alpha_3$ (position units)"),
}  # fmt: skip
PROFILES = {
    "M2 0.25": {2: 0.25},
    "M1 -0.6 + M2 0.25": {1: -0.6, 2: 0.25},
    "M1 + M2 + M3 0.5": {1: -0.6, 2: 0.25, 3: 0.5},
    "M2 0.25 + M3 0.5": {2: 0.25, 3: 0.5},
}


def _config(name: str, quick: bool, extra=()):
    from legjax import config

    return config.load(CONFIGS / f"{name}.toml", [*(QUICK_SWEEP if quick else ()), *extra])


def _panel(ds, out: Path, title: str, *, start=None, leg=None) -> Path:
    """One density panel with its colour bar (and, for a hexapod leg, the discussion's
    curve with a legend); ``title`` may hold a line break (no clipping)."""
    from legjax import plot
    from legjax.plot import density

    plt = plot._pyplot()
    fig, ax = plt.subplots(figsize=(4.8, 3.7), constrained_layout=True)
    mesh = plot.density_panel(ax, ds, start, float(ds["alpha"].values[0]), leg=leg)
    if leg is not None:
        density.draw_discussion_curve(ax, leg, ds.attrs.get("reference_leg", "L3"),
                                      ds["vbar"].values)  # fmt: skip
    density.colorbar(fig, mesh, ax)
    ax.set_title(title, fontsize=8.5)
    return plot._save(fig, out)


def _fig2(out: Path, quick: bool) -> list[Path]:
    from legjax import sweep

    cfg = _config("fig2", quick)
    ds = sweep.run_sweep(cfg)
    paths = []
    for leg in ("L1", "L2", "R1", "R2", "R3"):
        title = (f"Fig. 2 {leg}: p(phi) of {leg} against L3 (hexapod, Euler dt 0.01)\n"
                 "coupling scale alpha = 1: the caption's strengths")  # fmt: skip
        paths.append(_panel(ds, out / f"fig2_{leg}.png", title, leg=leg))
    return paths


def _fig3(out: Path, quick: bool) -> list[Path]:
    from legjax.plot import figures

    return [Path(figures.fig3(1, 0.9, -0.5, "retraction", out=out / "fig3_A-E.png"))]


def _chart(out: Path, quick: bool, mechanism: int, charts: dict, sets=()) -> Path:
    from legjax import progress
    from legjax.cube.store import StoreError
    from legjax.plot import chart as chart_plot
    from legjax.theory import chart

    # M3 converges geometrically (status "limit"): fewer points, not fewer cycles
    quick_set = QUICK_CHART if mechanism < 3 else QUICK_CHART_M3
    cfg = chart.load_chart_config(CONFIGS / f"chart_m{mechanism}.toml",
                                  [*(quick_set if quick else ()), *sets])  # fmt: skip
    # finished rows are kept in a hidden row store of this config until the whole run is
    # done (``reproduce``), so an interrupted run (the full M3 chart takes hours) reads every
    # chart it finished and resumes the one it was in
    path = out / f".chart-{cfg.hash()[:16]}.nc"
    try:
        store = chart.chart_store(path, cfg)
    except StoreError as e:  # rows of another legjax build: this run's own cache, redone
        log.warning("%s; computing the chart again", e)
        store = chart.chart_store(path, cfg, overwrite=True)
    rows = progress.throttled("row", f"Fig. {mechanism + 3}A (the M{mechanism} chart)")
    charts[mechanism] = ds = chart.run_chart(cfg, store=store, progress=rows)
    return Path(chart_plot.plot_chart(ds, out / f"fig{mechanism + 3}_A.png"))


def _compression(out: Path, charts: dict) -> list[Path]:
    from legjax.plot import chart as chart_plot

    ordered = [charts[m] for m in sorted(charts)]
    return [Path(chart_plot.plot_compression(ordered, out / "phase_compression.png"))]


def _densities(out: Path, quick: bool, fig: int) -> list[Path]:
    from legjax import sweep
    from legjax.theory.cube import run_theory

    paths, cache = [], {}
    for letter, name, start in DENSITIES[fig]:
        if name not in cache:
            cfg = _config(name, quick)
            cache[name] = (sweep.run_sweep(cfg), run_theory(cfg))
        sim, th = cache[name]
        a = float(sim["alpha"].values[0])
        sub = start[0]
        for ds, k, what in ((sim, 1, "simulated (Euler dt 0.01)"), (th, 2, "theory (exact)")):
            title = f"Fig. {fig}{letter}{k}: p(phi*_{sub}), M{fig - 3} alpha = {a:g}\n{what}"
            paths.append(_panel(ds, out / f"fig{fig}_{letter}{k}.png", title, start=start))
    return paths


def _m3_samples(out: Path, quick: bool) -> list[Path]:
    from legjax.plot import m3 as m3plot

    two, chaos = out / "fig6_two_cycle.png", out / "fig6_chaos.png"
    m3plot.plot_two_cycle(*TWO_CYCLE, two)
    m3plot.plot_example_iterates(*CHAOS, chaos)
    return [two, chaos]


def _fig4_b1_b2(out: Path, quick: bool) -> list[Path]:
    """The README's Fig. 4 B1 | B2: Euler against the exact theory with W1 per speed."""
    from legjax import sweep
    from legjax.plot.compare import plot_side_by_side
    from legjax.theory.cube import run_theory

    cfg = _config("fig4b", quick)
    path = plot_side_by_side(sweep.run_sweep(cfg), run_theory(cfg), out / "fig4_B1_B2.png")
    return [Path(path)]


def panels(quick: bool) -> list[tuple[str, Callable[[Path], list[Path]]]]:
    """(figure name, builder) in paper order; each builder writes its PNGs into a folder."""
    charts: dict = {}  # the A panels' charts, reused by the phase-compression landscape
    return [
        ("Fig. 2", lambda o: _fig2(o, quick)),
        ("Fig. 3", lambda o: _fig3(o, quick)),
        ("Fig. 4A", lambda o: [_chart(o, quick, 1, charts)]),
        ("Fig. 4B-C", lambda o: _densities(o, quick, 4)),
        ("Fig. 5A", lambda o: [_chart(o, quick, 2, charts)]),
        ("Fig. 5B-C", lambda o: _densities(o, quick, 5)),
        ("Fig. 6A", lambda o: [_chart(o, quick, 3, charts)]),
        ("Fig. 6B-C", lambda o: _densities(o, quick, 6)),
        ("Fig. 6A samples", lambda o: _m3_samples(o, quick)),
        ("Phase compression", lambda o: _compression(o, charts)),
    ]


def _beyond_chart(out: Path, quick: bool, name: str) -> list[Path]:
    """One combined-mechanism chart of ``docs/beyond.md`` (``BEYOND``), its dataset beside it."""
    from legjax.plot import beyond as beyond_plot
    from legjax.theory import combined

    axes, fixed, mark = BEYOND[name]
    n, _, kw = BEYOND_GRID[quick]
    grids = {k: np.linspace(lo, hi, n) for k, (lo, hi) in axes.items()}
    ds = combined.chart(grids, fixed, **kw)
    ds.to_netcdf(out / f"{name}.nc")
    return [beyond_plot.plot_combined(ds, out / f"{name}.png", mark=mark)]


def _beyond_profiles(out: Path, quick: bool) -> list[Path]:
    """The funnel question along vbar for the coupling sets of ``PROFILES``."""
    from legjax.plot import beyond as beyond_plot
    from legjax.theory import combined

    _, nv, kw = BEYOND_GRID[quick]
    v = np.linspace(0.05, 1.0, nv)
    charts = {}
    for label, cp in PROFILES.items():
        first, *rest = sorted(cp)
        fixed = {f"alpha{m}": cp[m] for m in rest}
        charts[label] = combined.chart({"vbar": v, f"alpha{first}": [cp[first]]}, fixed, **kw)
    return [beyond_plot.plot_profiles(charts, out / "beyond_profiles.png")]


def _fig2_speeds(cfg) -> np.ndarray:
    """Every other speed of the config's grid in [0.7, 0.95], plus 0.9 (docs/beyond.md's
    table holds all of them)."""
    v = np.asarray(cfg.vbar, float)
    return np.union1d(v[(v >= 0.7) & (v <= 0.95)][::2], [0.9])


def _beyond_fig2_states(out: Path, quick: bool) -> list[Path]:
    """Fig. 2's phase states from the hexapod's return map vs vbar (``netmap.sweep``)."""
    from legjax.plot import beyond as beyond_plot
    from legjax.theory import netmap

    cfg = _config("fig2", False)
    speeds, starts = BEYOND_NET[quick]["fig2"]
    v = _fig2_speeds(cfg) if speeds is None else np.asarray(speeds, float)
    ds = netmap.sweep(cfg, v, starts=starts)
    ds.to_netcdf(out / "beyond_fig2_states.nc")
    note = f", {starts} starts per speed (seed {ds.attrs['seed']}; the doc's table: 100)"
    return [beyond_plot.plot_fig2_states(ds, out / "beyond_fig2_states.png", note=note)]


def _beyond_two_way(out: Path, quick: bool) -> list[Path]:
    """The two-way pairs' phase states over (vbar, alpha) (``netmap.sweep``), one dataset per
    config beside the panel."""
    from legjax.plot import beyond as beyond_plot
    from legjax.theory import netmap

    speeds, scales, starts = BEYOND_NET[quick]["two_way"]
    charts = {}
    for name, (title, label) in TWO_WAY.items():
        ds = netmap.sweep(_config(name, False), speeds, scales, starts=starts)
        ds.attrs["alpha_label"] = label
        ds.to_netcdf(out / f"beyond_{name}.nc")
        charts[title] = ds
    return [beyond_plot.plot_two_way(charts, out / "beyond_two_way.png")]


def beyond_panels(quick: bool) -> list[tuple[str, Callable[[Path], list[Path]]]]:
    """(name, builder) of ``docs/beyond.md``'s panels (``legjax reproduce --beyond``)."""
    todo = [(name, lambda o, n=name: _beyond_chart(o, quick, n)) for name in BEYOND]
    return [
        *todo,
        ("beyond_profiles", lambda o: _beyond_profiles(o, quick)),
        ("beyond_fig2_states", lambda o: _beyond_fig2_states(o, quick)),
        ("beyond_two_way", lambda o: _beyond_two_way(o, quick)),
    ]


def reproduce(out_dir, *, quick: bool = False, progress=None,
              beyond: bool = False) -> dict[str, list[Path]]:  # fmt: skip
    """Write every panel into ``out_dir`` (``beyond``: the panels of ``docs/beyond.md``
    instead of the paper's); ``progress(done, total, name)`` after each figure. Returns
    {figure: [paths]} and writes ``timings.txt`` (seconds per figure)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    done, lines = {}, []
    todo = (beyond_panels if beyond else panels)(quick)
    for k, (name, build) in enumerate(todo, 1):
        t0 = time.perf_counter()
        done[name] = build(out)
        lines.append(f"{name}\t{time.perf_counter() - t0:.1f} s\t"
                     + " ".join(p.name for p in done[name]))  # fmt: skip
        if progress is not None:
            progress(k, len(todo), name)
    (out / "timings.txt").write_text("\n".join(lines) + "\n")
    for parts in out.glob(".chart-*.nc.parts"):  # the charts' row stores (``_chart``)
        shutil.rmtree(parts, ignore_errors=True)
    return done


def timing_table(out_dir) -> str:
    """The per-figure wall times of the last ``reproduce`` into ``out_dir`` (its
    ``timings.txt``) as a Markdown table with the total, for the end of ``legjax reproduce``
    and ``docs/reproduction.md``."""
    rows = [line.split("\t") for line in (Path(out_dir) / "timings.txt").read_text().splitlines()]
    secs = [float(r[1].split()[0]) for r in rows]
    lines = ["| figure | wall time (s) | panels |", "|---|---|---|"]
    lines += [f"| {r[0]} | {t:.1f} | {len(r[2].split()) if len(r) > 2 else 0} |"
              for r, t in zip(rows, secs, strict=True)]  # fmt: skip
    lines.append(f"| **total** | **{sum(secs):.1f}** | {sum(len(r[2].split()) for r in rows)} |")
    return "\n".join(lines)


def gallery_panels(quick: bool) -> list[tuple[str, Callable[[Path], list[Path]]]]:
    """(figure name, builder) of the README's gallery (``GALLERY``)."""
    sets = () if quick else GALLERY_CHART
    return [
        ("Fig. 2", lambda o: _fig2(o, quick)),
        ("Fig. 4A", lambda o: [_chart(o, quick, 1, {}, sets)]),
        ("Fig. 4 B1 | B2", lambda o: _fig4_b1_b2(o, quick)),
        ("Fig. 5A", lambda o: [_chart(o, quick, 2, {}, sets)]),
        ("Fig. 6A samples", lambda o: _m3_samples(o, quick)),
    ]


def gallery(out_dir=DOCS_IMG, *, quick: bool = False, progress=None) -> list[Path]:
    """Write exactly the README's gallery images (``GALLERY``) into ``out_dir`` (default
    ``docs/img/``), replacing them; the other panels their builders draw stay in a temporary
    folder. ``progress(done, total, name)`` after each figure. Returns the paths written."""
    import tempfile

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    todo = gallery_panels(quick)
    written = []
    with tempfile.TemporaryDirectory() as tmp:
        for k, (name, build) in enumerate(todo, 1):
            for path in build(Path(tmp)):
                if path.name in GALLERY:
                    written.append(Path(shutil.copyfile(path, out / path.name)))
            if progress is not None:
                progress(k, len(todo), name)
    return sorted(written, key=lambda p: GALLERY.index(p.name))


def expected_files(quick: bool = True) -> list[str]:
    """Every PNG name ``reproduce`` writes (for checks)."""
    names = [f"fig2_{leg}.png" for leg in ("L1", "L2", "R1", "R2", "R3")] + ["fig3_A-E.png"]
    for fig in (4, 5, 6):
        names.append(f"fig{fig}_A.png")
        names += [f"fig{fig}_{letter}{k}.png" for letter, _, _ in DENSITIES[fig] for k in (1, 2)]
    return names + ["fig6_two_cycle.png", "fig6_chaos.png", "phase_compression.png"]
