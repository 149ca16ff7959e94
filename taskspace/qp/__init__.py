"""The stacked QP over the whole trajectory, assembled sparse, and the solvers behind it.

Variables: the step dq of the free coordinates (``TrajectoryProblem.free``, m of nv) at knots
1..T, stacked knot-major (n = T m). The QP is

    minimise 1/2 dq^T H dq + g^T dq
    subject to   A dq = b          (equality terms, linearised: h + J dq = 0),
                 C dq <= u         (inequality terms, linearised: g + J dq <= 0),
                 lb <= dq <= ub    (joint limits),

with H = sum J^T J over the cost terms + the transition metric + lambda I (Levenberg-Marquardt
damping). H is block banded: knot t couples to knots t +- 1 through the transition metric
(diagonal blocks) and to t +- k through TVs of order k (full blocks). Its CSC pattern is fixed
per problem (``HessianPattern``); only the values change, so the sparse solver is set up once
and updated. Constraint rows change with the active set (a collision row exists only while
its pair is within the TV's activation distance); the solver is set up again when they do.

The modules: ``assembly`` (H's fixed pattern, ``assemble``, ``redamp``), ``relaxation``
(``relax`` and the least-norm correction), ``solvers`` (the banded shortcuts and
``QPSolver``'s backends).
"""

from __future__ import annotations

from uagrasp.taskspace.qp.assembly import (
    QP,
    ElasticQP,
    HessianPattern,
    QPRows,
    assemble,
    hessian_pattern,
    redamp,
)
from uagrasp.taskspace.qp.relaxation import least_norm_correction, linear_violation, relax
from uagrasp.taskspace.qp.solvers import QPSolution, QPSolver, banded_solve, box_banded_solve

__all__ = ["QP", "ElasticQP", "HessianPattern", "QPRows", "QPSolution", "QPSolver", "assemble",
           "banded_solve", "box_banded_solve", "hessian_pattern", "least_norm_correction",
           "linear_violation", "redamp", "relax"]
