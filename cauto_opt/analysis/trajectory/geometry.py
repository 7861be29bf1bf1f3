"""Geometric paths through waypoints in the bending-vector space: C^3 septic Bezier curves.

A multi-waypoint motion is planned as a *geometric path* ``u(s)`` times a *time scaling*
``s(t)`` (:mod:`~cauto_opt.analysis.trajectory.timescale`), instead of a chain of time-optimal
point-to-point segments whose bang-bang jerk makes the servo acceleration chatter.

The path
--------
Between consecutive waypoints ``P_k -> P_{k+1}`` the path is a septic Bezier curve in a local
parameter ``sigma = (s - s_k) / L_k`` with ``L_k = |P_{k+1} - P_k|`` (so ``s`` is close to the arc
length). It interpolates the waypoints and, at each *pass-through* waypoint, the first three
derivatives ``u_s``, ``u_ss``, ``u_sss`` prescribed there, so the path is C^3 in ``s``: with the
time scaling ``s(t)`` the servo angles (affine in ``u``) have continuous velocity and
acceleration everywhere, and continuous jerk wherever the jerk of ``s`` is (the cruise of a run).

* **Pass-through waypoint.** The derivatives are those of the circle through the waypoint and its
  two neighbours (tangent ``~ n_out t_in + n_in t_out``, curvature vector of magnitude
  ``2 |t_in x t_out| / |P_{k+1} - P_{k-1}|``, ``u_sss = -kappa^2 t``; straight when collinear).
  Points on a circle -- the experiment's border loop -- give a curve that matches that circle to
  third order at every waypoint, hence follows it closely: the servo signals are sinusoids.
* **Stop waypoint.** The motion comes to rest there (``s`` stops), so the direction may change
  abruptly. The path's ends, turns of :data:`MAX_PASS_TURN_DEG` or more (a reversal included),
  repeated waypoints and :attr:`PassThrough.STOP` make stop waypoints. A piece from a stop to a
  pass-through waypoint starts on the circle through the stop and the next two waypoints (a smooth
  start of the run; the chord if that would leave the workspace); between two stops the curve is
  the straight chord, linear in ``s`` (control points evenly spaced).

Admissibility by the convex-hull property
-----------------------------------------
A Bezier curve lies in the convex hull of its control points and the admissible set is convex
(:mod:`~cauto_opt.analysis.trajectory.space`), so a piece whose eight control points are admissible
is admissible everywhere -- no sampling needed. A piece that fails has the derivatives at its
pass-through ends halved (``u_s -> lambda u_s``, ``u_ss -> lambda^2 u_ss``, ``u_sss -> lambda^3
u_sss``: as if the path were reparametrised there) and, after :data:`MAX_HALVINGS`, those ends become stops; a straight chord
between admissible waypoints always passes, so every admissible waypoint list gives a path.

Derivative bounds by the hodograph
----------------------------------
The k-th derivative of a Bezier curve is a Bezier curve whose control points are k-th differences
of the original ones; a linear function (a servo row ``S_i``) of a Bezier curve is bounded by its
values at the control points. :meth:`BezierPath.derivative_bounds` therefore returns rigorous
per-servo bounds of ``|d^k angle_i / ds^k|`` on each piece (tightened by de Casteljau subdivision
into :data:`BOUND_SUBDIVISIONS` intervals, still rigorous), which the time scaling turns into
path speed, acceleration and jerk limits that imply every servo limit.
"""

from __future__ import annotations

import enum
import functools
import math
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import make_interp_spline

from cauto_opt.analysis.trajectory.errors import PlanningError
from cauto_opt.analysis.trajectory.space import DEFAULT_TOL_RAD, PLANNING_DOFS, PlanningSpace

__all__ = ["MAX_HALVINGS", "MAX_PASS_TURN_DEG", "BezierPath", "NodeMotion", "PlanningError", "build_path"]

#: Degree of the Bezier pieces (septic: position and first three derivatives at both ends).
DEGREE = 7
#: Waypoints where the path turns by this angle or more are stops [deg].
MAX_PASS_TURN_DEG = 90.0
#: Halvings of a pass-through waypoint's derivatives before it becomes a stop.
MAX_HALVINGS = 4
#: Waypoints closer than this are repeated waypoints [rad] (admissibility: the space's DEFAULT_TOL_RAD).
_TOL_RAD = 1e-8
#: Each piece's hodographs are split into this many equal parameter intervals (de Casteljau) before
#: taking the control-point maximum: the bound converges to the true maximum as O(1/splits^2).
BOUND_SUBDIVISIONS = 8
#: Half central angle beyond which the arc-length estimate of a piece is capped [rad].
_MAX_ARC_ANGLE_RAD = 0.5 * math.pi
#: Below this half angle the arc length equals the chord to double precision [rad].
_SMALL_ANGLE_RAD = 1e-6
#: Runs of at least this many nodes follow a quintic interpolating spline (with the two end
#: conditions per end, fewer nodes leave it underdetermined or a single polynomial).
SPLINE_MIN_NODES = 6
#: Degree of that spline (C^4; reproduced exactly by the septic pieces).
SPLINE_DEGREE = 5
#: Its end conditions: zero third and fourth derivatives ("natural" quintic spline); they ring
#: less than not-a-knot ends on unevenly spaced waypoints.
_SPLINE_ENDS = ([(3, 0.0), (4, 0.0)], [(3, 0.0), (4, 0.0)])
#: Binomial coefficients of the Bernstein bases of degree 0..DEGREE.
_BINOMIAL = tuple(np.array([math.comb(n, i) for i in range(n + 1)], dtype=float) for n in range(DEGREE + 1))


class NodeMotion(enum.Enum):
    """How the motion traverses a waypoint."""

    STOP = "stop"  # at rest (direction may change)
    PASS = "pass"  # passes through with continuous velocity and acceleration


def _bernstein(deg: int, sigma: np.ndarray) -> np.ndarray:
    """Bernstein basis of degree ``deg`` at ``sigma``, shape (N,) -> (N, deg + 1)."""
    i = np.arange(deg + 1)
    s = sigma[:, None]
    return _BINOMIAL[deg] * s**i * (1.0 - s) ** (deg - i)


def _hodograph(cp: np.ndarray, order: int) -> np.ndarray:
    """Control points of the ``order``-th sigma-derivative, shape (..., 8, 2) -> (..., 8 - order, 2)."""
    out = cp
    for r in range(order):
        out = (DEGREE - r) * np.diff(out, axis=-2)
    return out


def _restriction(deg: int, lo: float, hi: float) -> np.ndarray:
    """Matrix mapping Bezier coefficients on [0, 1] to those of the restriction to [lo, hi]."""
    eye = np.eye(deg + 1)

    def split(c: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray]:
        left, right = [c[0]], [c[-1]]
        while c.shape[0] > 1:
            c = (1.0 - t) * c[:-1] + t * c[1:]
            left.append(c[0])
            right.append(c[-1])
        return np.array(left), np.array(right[::-1])

    left, _ = split(eye, hi)
    _, mid = split(left, lo / hi)
    return mid


@functools.cache
def _subdivision_matrices(deg: int, splits: int) -> np.ndarray:
    """Stacked restriction matrices of ``splits`` equal intervals, shape (splits * (deg + 1), deg + 1)."""
    edges = np.linspace(0.0, 1.0, splits + 1)
    return np.concatenate([_restriction(deg, a, b) for a, b in zip(edges[:-1], edges[1:], strict=True)])


@dataclass(frozen=True, eq=False)
class BezierPath:
    """A C^2 (at pass-through waypoints) piecewise quintic Bezier path ``u(s)``.

    Attributes
    ----------
    control_points : ndarray, shape (m, 6, 2)
        Control points of the m pieces [rad].
    lengths : ndarray, shape (m,)
        Parameter length ``L`` of each piece (its chord) [rad].
    node_points : ndarray, shape (m + 1, 2)
        Distinct consecutive waypoints (repeated waypoints merged) [rad].
    node_motion : tuple of NodeMotion, length m + 1
    node_tangent : ndarray, shape (m + 1, 2)
        ``du/ds`` at each node (zero at stops, where the motion is at rest) [rad/rad].
    node_index : ndarray of int, shape (k,)
        For each input waypoint, its node.
    halved : int
        Pass-through waypoints whose derivatives were reduced to stay inside the workspace.
    """

    control_points: np.ndarray
    lengths: np.ndarray
    node_points: np.ndarray
    node_motion: tuple[NodeMotion, ...]
    node_tangent: np.ndarray
    node_index: np.ndarray
    halved: int = 0

    @property
    def n_pieces(self) -> int:
        """Number of Bezier pieces m."""
        return int(self.lengths.size)

    @property
    def starts(self) -> np.ndarray:
        """Parameter ``s`` at each node, shape (m + 1,) [rad]."""
        return np.concatenate([[0.0], np.cumsum(self.lengths)])

    def runs(self) -> list[tuple[int, int]]:
        """Maximal piece ranges ``[i, j)`` between consecutive stop nodes (one time scaling each)."""
        stops = [k for k, m in enumerate(self.node_motion) if m is NodeMotion.STOP]
        return [(a, b) for a, b in zip(stops[:-1], stops[1:], strict=True) if b > a]

    def evaluate(self, piece: np.ndarray, sigma: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Position and s-derivatives at local parameters.

        Parameters
        ----------
        piece : ndarray of int, shape (N,)
        sigma : ndarray, shape (N,)
            Local parameter in [0, 1].

        Returns
        -------
        u, u_s, u_ss : ndarray, shape (N, 2)
            ``u`` [rad], ``du/ds`` [rad/rad], ``d2u/ds2`` [rad/rad^2].
        """
        cp = self.control_points[piece]
        length = self.lengths[piece][:, None]
        u = np.einsum("ni,nid->nd", _bernstein(DEGREE, sigma), cp)
        du = np.einsum("ni,nid->nd", _bernstein(DEGREE - 1, sigma), _hodograph(cp, 1)) / length
        ddu = np.einsum("ni,nid->nd", _bernstein(DEGREE - 2, sigma), _hodograph(cp, 2)) / length**2
        return u, du, ddu

    def derivative_bounds(self, servo_matrix: np.ndarray) -> np.ndarray:
        """Rigorous bounds of ``|d^k angle_i / ds^k|`` on each piece, k = 1, 2, 3.

        Parameters
        ----------
        servo_matrix : ndarray, shape (n, 2)
            ``d angle / d u`` [rad/rad].

        Returns
        -------
        ndarray, shape (3, m, n)
            Bound of the k-th derivative of servo i's angle on piece p [rad/rad^k].
        """
        out = np.empty((3, self.n_pieces, servo_matrix.shape[0]))
        for k in (1, 2, 3):
            h = _hodograph(self.control_points, k) @ servo_matrix.T  # (m, 8 - k, n)
            sub = np.einsum("ij,mjn->min", _subdivision_matrices(DEGREE - k, BOUND_SUBDIVISIONS), h)
            out[k - 1] = np.max(np.abs(sub), axis=1) / self.lengths[:, None] ** k
        return out


def _circle_derivatives(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit tangent and curvature vector at ``b`` of the circle through a, b, c (each (2,))."""
    d_in, d_out = b - a, c - b
    n_in, n_out = float(np.hypot(*d_in)), float(np.hypot(*d_out))
    t_in, t_out = d_in / n_in, d_out / n_out
    tangent = n_out * t_in + n_in * t_out
    tangent /= float(np.hypot(*tangent))
    cross = float(t_in[0] * t_out[1] - t_in[1] * t_out[0])
    kappa = 2.0 * cross / float(np.hypot(*(c - a)))  # signed curvature, 2 sin(turn) / chord
    normal = np.array([-tangent[1], tangent[0]])
    return tangent, kappa * normal


def _circle_jerk(tangent: np.ndarray, curvature: np.ndarray) -> np.ndarray:
    """Third s-derivative of a circle (constant curvature) at unit ``tangent``: ``-|kappa|^2 t``."""
    return -float(curvature @ curvature) * tangent


def _circle_end(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit tangent (toward b) and curvature vector at ``a`` of the circle through a, b, c (each (2,)).

    Straight (chord direction, zero curvature) when the points are collinear.
    """
    ab, ac = b - a, c - a
    chord = ab / float(np.hypot(*ab))
    cross = float(ab[0] * ac[1] - ab[1] * ac[0])
    if abs(cross) <= _TOL_RAD * float(np.hypot(*ab) * np.hypot(*ac)):
        return chord, np.zeros(PLANNING_DOFS)
    # circumcentre relative to a
    sa, sc = float(ab @ ab), float(ac @ ac)
    centre = np.array([ac[1] * sa - ab[1] * sc, ab[0] * sc - ac[0] * sa]) / (2.0 * cross)
    radius_sq = float(centre @ centre)
    tangent = np.array([-centre[1], centre[0]]) / math.sqrt(radius_sq)
    if float(tangent @ ab) < 0.0:
        tangent = -tangent
    return tangent, centre / radius_sq


def _arc_length(chord_length: float, chord: np.ndarray, t0: np.ndarray, t1: np.ndarray) -> float:
    """Parameter length of a piece: the arc length of a circular arc with the piece's chord and
    mean end-tangent angle ``alpha`` to it, ``c alpha / sin alpha`` (the chord when straight).

    Exact for pieces on a circle, which makes ``s`` the arc length there and ``|u_s| = 1``: the
    path speed then does not ripple from piece to piece.
    """
    angles = []
    for t in (t0, t1):
        norm = float(np.hypot(*t))
        angles.append(math.acos(min(1.0, max(-1.0, float(t @ chord) / norm))) if norm > 0.0 else 0.0)
    alpha = min(0.5 * (angles[0] + angles[1]), _MAX_ARC_ANGLE_RAD)
    return chord_length * (alpha / math.sin(alpha) if alpha > _SMALL_ANGLE_RAD else 1.0)


def _control_points(p0, end0, p1, end1, length: float) -> np.ndarray:
    """Septic Bezier from end positions and s-derivatives ``(u_s, u_ss, u_sss)`` over a parameter length."""
    n = DEGREE
    c1, c2, c3 = n, n * (n - 1), n * (n - 1) * (n - 2)
    v0, a0, j0 = (length**r * d for r, d in zip((1, 2, 3), end0, strict=True))
    v1, a1, j1 = (length**r * d for r, d in zip((1, 2, 3), end1, strict=True))
    b1 = p0 + v0 / c1
    b2 = 2.0 * b1 - p0 + a0 / c2
    b3 = 3.0 * b2 - 3.0 * b1 + p0 + j0 / c3
    b6 = p1 - v1 / c1
    b5 = 2.0 * b6 - p1 + a1 / c2
    b4 = p1 - 3.0 * b6 + 3.0 * b5 - j1 / c3
    return np.stack([p0, b1, b2, b3, b4, b5, b6, p1])


_Derivs = tuple[np.ndarray, np.ndarray, np.ndarray]


def _run_derivatives(
    nodes: np.ndarray, motion: list[NodeMotion], chords: np.ndarray
) -> tuple[list[_Derivs | None], list[list[_Derivs | None]], np.ndarray]:
    """Derivatives ``(u_s, u_ss, u_sss)`` at pass-through nodes and at the stop ends of each run, and
    the parameter length of every piece.

    A run of at least :data:`SPLINE_MIN_NODES` nodes takes them from the quintic interpolating
    spline through its nodes (natural ends, chord-length knots): the septic Hermite pieces then
    reproduce that C^4 spline exactly, so curvature varies smoothly along the run. Shorter runs use
    the circle through each node and its neighbours (and, at a stop end, the circle through the
    next two nodes), with arc-length piece lengths.
    """
    m = chords.size
    node_data: list[_Derivs | None] = [None] * (m + 1)
    stop_data: list[list[_Derivs | None]] = [[None, None] for _ in range(m)]
    lengths = chords.copy()
    stops = [k for k, mo in enumerate(motion) if mo is NodeMotion.STOP]
    for a, b in zip(stops[:-1], stops[1:], strict=True):
        if b - a < 2:
            continue  # a single piece between stops: the chord
        if b - a + 1 >= SPLINE_MIN_NODES:
            knots = np.concatenate([[0.0], np.cumsum(chords[a:b])])
            spline = make_interp_spline(knots, nodes[a : b + 1], k=SPLINE_DEGREE, bc_type=_SPLINE_ENDS)
            d = [spline(knots, nu) for nu in (1, 2, 3)]
            for i, k in enumerate(range(a, b + 1)):
                node_data[k] = (d[0][i], d[1][i], d[2][i])
            stop_data[a][0], stop_data[b - 1][1] = node_data[a], node_data[b]
            node_data[a] = node_data[b] = None
            continue
        for k in range(a + 1, b):
            t, kv = _circle_derivatives(nodes[k - 1], nodes[k], nodes[k + 1])
            node_data[k] = (t, kv, _circle_jerk(t, kv))
        t0, k0 = _circle_end(nodes[a], nodes[a + 1], nodes[a + 2])
        stop_data[a][0] = (t0, k0, _circle_jerk(t0, k0))
        t1, k1 = _circle_end(nodes[b], nodes[b - 1], nodes[b - 2])
        stop_data[b - 1][1] = (-t1, k1, _circle_jerk(-t1, k1))
        for p in range(a, b):
            e0 = node_data[p][0] if node_data[p] is not None else stop_data[p][0][0]
            e1 = node_data[p + 1][0] if node_data[p + 1] is not None else stop_data[p][1][0]
            lengths[p] = _arc_length(chords[p], (nodes[p + 1] - nodes[p]) / chords[p], e0, e1)
    return node_data, stop_data, lengths


def build_path(space: PlanningSpace, points: np.ndarray, pass_through: bool, stops: frozenset[int] = frozenset()) -> BezierPath:
    """Build the C^2 path through admissible waypoints (see the module docstring).

    Parameters
    ----------
    space : PlanningSpace
    points : ndarray, shape (k, 2)
        Admissible waypoints [rad], k >= 2.
    pass_through : bool
        Pass through interior waypoints where possible (else stop at every waypoint).
    stops : frozenset of int
        Nodes (indices after merging repeated waypoints, as ``node_index``) that are stops anyway.

    Returns
    -------
    BezierPath
        With zero pieces when every waypoint is the same point.
    """
    pts = np.asarray(points, float)
    keep = [0]
    repeated = set()
    for i in range(1, pts.shape[0]):
        if np.hypot(*(pts[i] - pts[keep[-1]])) > _TOL_RAD:
            keep.append(i)
        else:
            repeated.add(len(keep) - 1)
    node_index = np.zeros(pts.shape[0], dtype=int)
    for j, i in enumerate(keep):
        node_index[i:] = j
    nodes = pts[keep]
    m = nodes.shape[0] - 1
    motion = [NodeMotion.STOP] * (m + 1)
    cos_max_turn = math.cos(math.radians(MAX_PASS_TURN_DEG))
    if pass_through:
        for k in range(1, m):
            d_in, d_out = nodes[k] - nodes[k - 1], nodes[k + 1] - nodes[k]
            cos_turn = float(d_in @ d_out) / float(np.hypot(*d_in) * np.hypot(*d_out))
            if k in repeated or k in stops or cos_turn <= cos_max_turn:
                continue
            motion[k] = NodeMotion.PASS
    chords = np.hypot(*(np.diff(nodes, axis=0).T)) if m else np.zeros(0)
    node_data, stop_data, lengths = _run_derivatives(nodes, motion, chords)
    scale = np.ones(m + 1)
    halvings = np.zeros(m + 1, dtype=int)
    cps = np.zeros((m, DEGREE + 1, PLANNING_DOFS))
    pending = list(range(m))
    use_stop_data = np.ones((m, 2), dtype=bool)
    while pending:
        p = pending.pop(0)
        chord = (nodes[p + 1] - nodes[p]) / chords[p]
        ends = []
        for side, k in enumerate((p, p + 1)):
            if motion[k] is NodeMotion.PASS:
                ends.append(tuple(scale[k] ** (r + 1) * node_data[k][r] for r in range(3)))
            elif use_stop_data[p, side] and stop_data[p][side] is not None:
                ends.append(stop_data[p][side])
            else:
                ends.append((chord, np.zeros(PLANNING_DOFS), np.zeros(PLANNING_DOFS)))
        cps[p] = _control_points(nodes[p], ends[0], nodes[p + 1], ends[1], lengths[p])
        if np.all(space.violation(cps[p]) <= DEFAULT_TOL_RAD):
            continue
        if np.any(use_stop_data[p]):
            use_stop_data[p] = False
            pending.insert(0, p)
            continue
        if all(motion[k] is NodeMotion.STOP for k in (p, p + 1)):
            raise PlanningError(f"straight piece {p} leaves the workspace (non-convex limits?)")
        for k in (p, p + 1):
            if motion[k] is NodeMotion.PASS:
                halvings[k] += 1
                scale[k] *= 0.5
                if halvings[k] > MAX_HALVINGS:
                    motion[k] = NodeMotion.STOP
                for q in (k - 1, k):  # both pieces at the node change
                    if 0 <= q < m and q not in pending:
                        pending.append(q)
    tangent = np.array([d[0] if d is not None else np.zeros(PLANNING_DOFS) for d in node_data]).reshape(-1, PLANNING_DOFS)
    node_tangent = np.where(np.array([mo is NodeMotion.PASS for mo in motion])[:, None], scale[:, None] * tangent, 0.0)
    return BezierPath(
        control_points=cps,
        lengths=lengths,
        node_points=nodes,
        node_motion=tuple(motion),
        node_tangent=node_tangent,
        node_index=node_index,
        halved=int(np.sum(halvings > 0)),
    )
