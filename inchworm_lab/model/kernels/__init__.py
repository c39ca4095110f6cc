"""Compiled (numba) per-shape kernels for the model's hot loops, one file per domain.

The contact search and the friction reduction are a few hundred scalar operations per shape
with data-dependent branches (grid scan, critical points, root refinement); in numpy they cost
a few ms of dispatch per call whatever the batch size, which put a quasi-static gait cycle at
50 ms. Here each shape is one compiled loop; the Python modules pack parameters and unpack
results. In order:

* shape.py: the shape f, f' of one body (as shape.ShapeModel) and the layout of the robot
  constants every kernel reads (`CONSTS`; contact.kernel_consts builds the array);
* contacts.py: the contact crossings of one shape (contact.py describes the algorithm) and
  tracking the crossings of a neighbouring shape;
* friction.py: the friction row of one shape (`FR` names its columns);
* coulomb.py: the Coulomb-type law's loads, ratio, force and right-hand side (`CO`,
  `COULOMB_LEG`, `CS`: a shape's state, exact or a piece's Chebyshev series);
* ode.py: the viscous law's dynamic right-hand side on one smooth piece;
* rosenbrock.py: RODAS4, the compiled stiff integrator of the dynamic model's pieces;
* chebyshev.py: one point of a Chebyshev-patch surrogate (surrogate.py) and its feasibility
  test (`SUR` names a shape surrogate's outputs);
* legs.py: the friction-switch search along gait legs and the shape-space fields at
  quadrature nodes (locomotion.py; `LEG` names their columns);
* fit.py: the warm Levenberg-Marquardt A(t) fit on the marker surrogate (shape_fit.py);
* sma.py: the SMA coils' response to the duty, the lag and the thermal model (model/sma.py);
* cache.py: the one stamp that keeps numba's on-disk cache right across these files.

Column layouts are NamedTuples of indices (`FR.damping`, `CO.ratio`, ...): numba reads a
global tuple as a compile-time constant, so a named column costs what a literal index does.
"""

from __future__ import annotations

from . import (
    cache,
    chebyshev,
    contacts,
    coulomb,
    fit,
    friction,
    legs,
    ode,
    rosenbrock,
    shape,
    sma,
)
from .chebyshev import (
    CW,
    SUR,
    ChartData,
    ChartWork,
    ShapePoint,
    SurrogateData,
    chart_point,
    radius_point,
    surrogate_batch,
    surrogate_feasible,
    surrogate_many,
    surrogate_point,
    surrogate_work,
)
from .contacts import GRID, MAX_CROSS, XTOL, contacts_many, contacts_one, track_crossing
from .coulomb import (
    CO,
    COULOMB_LEG,
    CS,
    INNER_CAP,
    N_CO,
    N_CS,
    CoulombLegPoint,
    CoulombRow,
    coulomb_leg_jac,
    coulomb_leg_points,
    coulomb_leg_rhs,
    coulomb_leg_solve,
    coulomb_loads,
    coulomb_many,
    coulomb_one,
    coulomb_piece_jac,
    coulomb_piece_rhs,
    coulomb_piece_solve,
    coulomb_states,
    state_force,
)
from .fit import marker_fit
from .friction import FR, N_ROW, FrictionRow, friction_many, friction_one, friction_tracked
from .legs import LEG, N_EVENTS, LegField, leg_fields, switch_points
from .ode import piece_jac, piece_rhs, piece_solve
from .rosenbrock import RODAS, rodas4
from .shape import CONSTS, Consts, height, height_slope, slope
from .sma import lag_response, thermal_response

_MODULES = (chebyshev, contacts, coulomb, fit, friction, legs, ode, rosenbrock, shape, sma)


#: the folders numba caches the kernels in, checked against one stamp of this package's
#: sources before any kernel runs (numba reads its index at the first call)
CACHE_DIRS = cache.stamp_package(_MODULES, __path__[0])


def is_compiled() -> bool:
    """Whether numba's on-disk cache holds the kernels (else the first call compiles them,
    about 20 s): for telling a user why the first run after installing is slow."""
    return cache.is_compiled(CACHE_DIRS)


__all__ = [
    "CO", "CONSTS", "COULOMB_LEG", "CW", "FR", "GRID", "LEG", "MAX_CROSS",
    "N_CO", "N_EVENTS", "N_ROW", "SUR", "XTOL", "ChartData", "ChartWork", "Consts",
    "CoulombLegPoint", "CoulombRow", "FrictionRow", "LegField", "ShapePoint", "SurrogateData",
    "CS", "INNER_CAP", "N_CS", "RODAS", "chart_point", "contacts_many", "contacts_one",
    "coulomb_leg_jac", "coulomb_leg_solve", "coulomb_piece_jac", "coulomb_piece_rhs",
    "coulomb_piece_solve", "coulomb_states", "piece_solve", "rodas4",
    "state_force",
    "coulomb_leg_points", "coulomb_leg_rhs", "coulomb_loads", "coulomb_many", "coulomb_one",
    "friction_many", "friction_one", "friction_tracked", "height", "height_slope", "is_compiled",
    "lag_response", "leg_fields", "marker_fit", "piece_jac", "piece_rhs", "radius_point",
    "surrogate_batch",
    "surrogate_feasible", "surrogate_many", "surrogate_point", "surrogate_work", "slope",
    "switch_points", "thermal_response", "track_crossing",
]
