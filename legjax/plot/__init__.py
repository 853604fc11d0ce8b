"""Plots, the one layer that imports matplotlib (lazily, so ``import legjax`` stays light):
``density`` (density panels of cubes; re-exported here), ``chart`` (parameter charts),
``compare`` (side-by-side comparison), ``figures`` (the paper's figures), ``gait`` (footfall
plots) and ``m3`` (M3 bifurcation diagrams and iterates).
"""

from legjax.plot.density import _edges as _edges
from legjax.plot.density import _pyplot as _pyplot
from legjax.plot.density import _save as _save
from legjax.plot.density import density_panel as density_panel
from legjax.plot.density import discussion_curves as discussion_curves
from legjax.plot.density import plot_comparison as plot_comparison
from legjax.plot.density import plot_cube as plot_cube
from legjax.plot.density import plot_network as plot_network
