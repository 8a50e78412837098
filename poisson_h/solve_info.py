"""Diagnostics shared by the Poisson solvers."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class SolveInfo:
    """Diagnostics of one batched solve."""

    cycles: int  #: iterations run (CG iterations or V-cycles; 0 for the direct solver), worst slice
    residual: float  #: final max-norm relative residual, worst slice [-]
    seconds: float  #: wall time of the solve [s]
    converged: bool  #: residual <= tol
