"""Theory: the exact side of legjax.

``cycle`` (one sender cycle, exact and symbolic), ``returnmap`` (return maps Sigma, Sigma^n,
Sigma*, phi*, densities, fixed sets; re-exported here so ``from legjax import theory;
theory.first_return(...)`` works), ``paper`` (the paper's closed forms), ``chart`` (parameter
charts), ``boundaries`` (agreement with the paper's boundaries), ``m3dyn`` (M3's regions II/III
dynamics) and ``cube`` (theoretical cubes with the sweep's schema).

Imports the cube layer and below; never plotting or the CLI.
"""

from legjax.theory.returnmap import MICRO as MICRO
from legjax.theory.returnmap import STARTS as STARTS
from legjax.theory.returnmap import STATUS as STATUS
from legjax.theory.returnmap import TOL as TOL
from legjax.theory.returnmap import Asymptotic as Asymptotic
from legjax.theory.returnmap import Density as Density
from legjax.theory.returnmap import FixedSet as FixedSet
from legjax.theory.returnmap import Piece as Piece
from legjax.theory.returnmap import PiecewiseMap as PiecewiseMap
from legjax.theory.returnmap import PrecisionWarning as PrecisionWarning
from legjax.theory.returnmap import _start as _start  # used by m3dyn's tables
from legjax.theory.returnmap import asymptotic as asymptotic
from legjax.theory.returnmap import classify as classify
from legjax.theory.returnmap import density as density
from legjax.theory.returnmap import first_return as first_return
from legjax.theory.returnmap import fixed_points as fixed_points
from legjax.theory.returnmap import geometry as geometry
from legjax.theory.returnmap import iterate as iterate
from legjax.theory.returnmap import iterations as iterations
from legjax.theory.returnmap import phi_star as phi_star
from legjax.theory.returnmap import trajectory as trajectory
