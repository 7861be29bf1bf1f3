"""The numerical tolerances that more than one module applies, defined once.

A solver and the compiled code generated from it must stop at the same point: the inverse
kinematics in numpy/CasADi (:mod:`cauto_opt.analysis.ik.solver`), its structured path
(:mod:`cauto_opt.analysis.ik.structured`) and its generated C (:mod:`cauto_opt.analysis.ik.codegen`)
accept a KKT point by the same two numbers; the tension-feasibility fixed point in numpy
(:mod:`cauto_opt.analysis.wrench.feasibility`) and in C (:mod:`cauto_opt.analysis.wrench.kernel`)
share its iteration limits and stopping rules. Each module imports them from here, so none of those
modules needs another for its numbers (no import circle held together by a constant). Nothing here
imports anything.
"""

__all__ = [
    "CLARABEL_FIXED_POINT_TOL_N",
    "EXACT_QP_FIXED_POINT_TOL_N",
    "FIXED_POINT_MAX_ITER",
    "FIXED_POINT_TOL_N",
    "LENGTH_TOL_M",
    "NOT_HOLDABLE_ITER",
    "QP_BOUND_RELAX_N",
    "SOURCE_SWITCH_FIXED_POINT_TOL_N",
    "STATIONARITY_TOL",
    "VIOLATION_TOL",
]

# inverse kinematics: when a point is a KKT point ---------------------------------------------------
#: Largest Lagrangian-gradient norm accepted as a KKT point [N] (objective gradients are in N).
STATIONARITY_TOL = 1e-7
#: Largest bound/constraint violation accepted (constraints scaled to rad, m) [rad or m].
VIOLATION_TOL = 1e-10

# tension feasibility: the fixed point deflections -> linearised structure -> optimal tensions -----
#: Outer fixed-point iterations and the tolerance on the change of the tensions [N] between iterations.
FIXED_POINT_MAX_ITER = 25
FIXED_POINT_TOL_N = 1e-9
#: Where the tensions come from the Clarabel QP (a length limit binds) they are only accurate to the
#: interior-point tolerance (changes of 1e-9 to 1e-7 N from one solve to the next at the same
#: pose, measured on the larmbot preset), so FIXED_POINT_TOL_N is never reached: those poses stop
#: when the change is below this solver-accuracy level [N] instead of running FIXED_POINT_MAX_ITER.
CLARABEL_FIXED_POINT_TOL_N = 1e-6
#: The same for the exact enumeration QP (:mod:`cauto_opt.analysis.wrench.exact_lp`): its bounds are
#: relaxed by QP_BOUND_RELAX_N, so successive passes move by round-off of that order [N].
EXACT_QP_FIXED_POINT_TOL_N = 1e-8
#: Tensions that alternate between the closed form and the enumeration QP (an optimum within the
#: QP's bound relaxation of a length limit) are converged when they move by less than this [N].
SOURCE_SWITCH_FIXED_POINT_TOL_N = 1e-6
#: Where the nominal load cannot be held the tensions are clipped to the limits and the deflections
#: follow them; those poses stop after this many iterations.
NOT_HOLDABLE_ITER = 3
#: The tension QP is solved with the limits widened by this much [N] (robust at the boundary);
#: its solution is then clipped into the limits. Same relaxation of the length rows [N of compression].
QP_BOUND_RELAX_N = 1e-7
#: Tolerance of the closed-form tendon-length checks [m].
LENGTH_TOL_M = 1e-12
