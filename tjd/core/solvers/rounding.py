"""Rounding of the solver's intervals, so that one task gives one answer (pure numpy)."""

from __future__ import annotations

import numpy as np

__all__ = ["INTERVAL_BITS", "quantised"]


#: Intervals are rounded to this many significant bits (a relative step of
#: about 1.2e-10): see :func:`quantised`.
INTERVAL_BITS = 33


def quantised(h: np.ndarray) -> np.ndarray:
    """``h`` rounded to :data:`INTERVAL_BITS` significant bits, shape kept.

    A solve's last iterate carries the rounding of its factorisations (and
    IPOPT's MUMPS may order its work differently between runs), so two solves
    of one task can end a few ulps apart (measured with CasADi's own SQP,
    which kept qpOASES's state across solves: up to 4e-16 relative).
    Rounding to a grid 1e6 times coarser
    makes the answer the same bytes on every run, unless an interval falls
    within those few ulps of a grid point (about 1 task in 10^5). The
    rounding moves every limit by ~1e-10 relative, well inside the
    optimiser's 1e-9 margin.
    """
    mantissa, exponent = np.frexp(h)
    return np.ldexp(np.round(np.ldexp(mantissa, INTERVAL_BITS)), exponent - INTERVAL_BITS)
