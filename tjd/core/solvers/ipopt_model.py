"""IPOPT's built solver for one structure: its NLP, its options, and the two stages
of large free-knot models (:mod:`.continuation`).

IPOPT with MUMPS is the fallback of our SQP and our interior point, and the
backend of free-knot structures (docs/solver.md, "Backends" and "Free knots").
"""

from __future__ import annotations

import threading
from dataclasses import dataclass

import casadi as ca

from .continuation import WARM_START, first_stage
from .model import SymbolicNlp, build_model
from .outcome import BuiltSizes
from .structure import StructureKey
from .watch import IterationWatch, silent_stdout

__all__ = ["FREE_KNOT_SCALAR_VARIABLES", "IpoptModel", "build_ipopt", "ipopt_nlp", "ipopt_options"]

#: Free-knot structures of at most this many variables get scalar expressions (SX)
#: in IPOPT's model (the paper task with 2 free knots per gap has 68).
FREE_KNOT_SCALAR_VARIABLES = 300


@dataclass
class IpoptModel(BuiltSizes):
    """One built IPOPT solver, its iteration callback and row counts."""

    solver: ca.Function
    watch: IterationWatch
    lock: threading.Lock
    #: Large free-knot models: the first of two stages (:mod:`.continuation`).
    first: ca.Function | None = None


def ipopt_options(
    watch: IterationWatch, free_knots: bool = False, position_rows: bool = False
) -> tuple[str, dict]:
    """IPOPT's plugin name and options; ``position_rows``: the model has position rows."""
    options = {
        "iteration_callback": watch,
        "print_time": False,
        "error_on_fail": False,
        "ipopt.print_level": 0,
        "ipopt.sb": "yes",
        "ipopt.tol": 1e-10,
        "ipopt.max_iter": 1000,
        "ipopt.mu_strategy": "adaptive",
        # MUMPS ordering AMF: half the time of the default (automatic) choice
        # at M = 400, N = 7, the same iterates (docs/solver.md).
        "ipopt.mumps_pivot_order": 2,
    }
    if not free_knots:
        # Globalisation of the adaptive barrier by the KKT error: the same
        # optima, fewer iterations (N = 7, M = 30/100/200 six seeds each:
        # 300 against 318; M = 1000 two seeds: 47 against 67; docs/solver.md).
        # With free knots IPOPT's own (obj-constr-filter) suits better: Table 3
        # ratios and minimum time 161 iterations against 239; N = 7, M = 30/50
        # three seeds each 1165 against 1245.
        options["ipopt.adaptive_mu_globalization"] = "kkt-error"
    if position_rows:
        # IPOPT relaxes every bound by 1e-8 relative by default; its answer then breaks
        # a row aimed 1e-9 inside its limit by up to 9e-9, which time scaling cannot
        # repair for position limits (nor anything for a moving start), so the answer
        # had no feasible point. Unrelaxed: the same 46 iterations (N = 3, M = 13).
        options["ipopt.bound_relax_factor"] = 0.0
    return "ipopt", options


def build_ipopt(key: StructureKey) -> IpoptModel:
    x, p, f, g, row_counts = ipopt_nlp(key)
    watch = IterationWatch(f"watch_{id(key)}", x.shape[0], g.shape[0], p.shape[0])
    plugin, options = ipopt_options(watch, key.free_knots > 0, key.has_position_limits)
    first = None
    if key.free_knots > 0 and key.n_variables > FREE_KNOT_SCALAR_VARIABLES:
        first = first_stage(key, options)
        options = {**options, **WARM_START}
    with silent_stdout():
        solver = ca.nlpsol("tjd", plugin, {"x": x, "p": p, "f": f, "g": g}, options)
    return IpoptModel(
        key=key,
        n_x=x.shape[0],
        n_g=g.shape[0],
        rows=row_counts,
        solver=solver,
        watch=watch,
        lock=threading.Lock(),
        first=first,
    )


def ipopt_nlp(key: StructureKey) -> SymbolicNlp:
    """IPOPT's NLP (:func:`.model.build_model`) for ``key``.

    Free-knot structures (docs/solver.md, "Free knots") get the continuous
    velocity rows (the one-row form jumps where an acceleration zero meets
    a knot, which free knots seek: N = 7, M = 50, 162 iterations instead of
    477), the knot-spacing term, and scalar expressions up to
    :data:`FREE_KNOT_SCALAR_VARIABLES` variables (the paper task's
    evaluations about 5x cheaper than with matrix expressions). Without
    free knots the model is the one every earlier release built.
    """
    if key.free_knots == 0:
        return build_model(key)
    scalar = key.n_variables <= FREE_KNOT_SCALAR_VARIABLES
    return build_model(key, continuous_peaks=True, scalar=scalar, regularise=True)
