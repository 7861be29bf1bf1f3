"""The exported MJCF (``cauto-opt twin export``): the twin's model, opening at its neutral pretensioned pose.

The twin's own code drives tendon-length actuators and puts the state where it wants it; a user of
the file in MuJoCo's viewer gets ``qpos0`` and ``ctrl = 0``. The exported model therefore starts at
the *neutral pose*: the straight torso held by the servos with the same pretension on every tendon
(:func:`default_pretension_N` unless given, as the trajectory commands and the
twin's modes), found by the twin's statics: the fixed-tension equilibrium, the servo angles that
hold it (:func:`~cauto_opt.twin.statics.servo_held_angles`) and the servo-held equilibrium at those
angles. :func:`~cauto_opt.twin.mjcf.build_mjcf` writes it as ``qpos0`` (axial slides), the keyframe
``neutral`` (every joint) and the zero of the servo-angle actuators.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cauto_opt.errors import InputError
from cauto_opt.model.design import Design
from cauto_opt.model.servo import servo_angle_limits_rad, tendon_lengths_from_servo_angles
from cauto_opt.twin.engine import Twin
from cauto_opt.twin.mjcf import NeutralPose, TwinSpec, build_mjcf, compile_model, twin_spec
from cauto_opt.twin.statics import servo_held_angles, twin_statics

__all__ = ["NEUTRAL_PRETENSION_PER_MIN", "ExportedTwin", "default_pretension_N", "export_mjcf", "neutral_pose"]


#: Neutral pretension as a multiple of ``tension_min_N``: the trajectory commands' default
#: (:data:`cauto_opt.analysis.trajectory.commands.DEFAULT_PRETENSION_PER_MIN`, not imported: that
#: package loads the planner) and the twin's modes.
NEUTRAL_PRETENSION_PER_MIN = 4.0


def default_pretension_N(design: Design) -> float:
    """The neutral pretension [N]: ``NEUTRAL_PRETENSION_PER_MIN x tension_min_N``, at most ``tension_max_N``."""
    return min(NEUTRAL_PRETENSION_PER_MIN * design.tension_min_N, design.tension_max_N)


def neutral_pose(design: Design, spec: TwinSpec | None = None, pretension_N: float | None = None, twin: Twin | None = None) -> NeutralPose:
    """The servo-held straight torso with ``pretension_N`` on every tendon, in the twin of ``spec``.

    Raises
    ------
    InputError
        A pretension outside ``[0, tension_max_N]``, or set points outside the servo range.
    CautoOptError
        The statics did not converge.
    """
    pre = default_pretension_N(design) if pretension_N is None else float(pretension_N)
    if not (math.isfinite(pre) and 0.0 <= pre <= design.tension_max_N):
        raise InputError("--pretension-n", pretension_N, f"a tension in [0, tension_max_N = {design.tension_max_N:g}] N")
    twin = twin or Twin(design, spec or twin_spec(design))
    angles, held = servo_held_angles(design, np.full(design.n_tendons, pre), twin)
    lo, hi = servo_angle_limits_rad(design)
    if np.any(angles < lo) or np.any(angles > hi):
        raise InputError("--pretension-n", pre, f"a pretension whose set points lie in the servo range [0, {design.servo_range_deg:g}] deg "
                         f"(they would be {np.degrees(angles).round(3).tolist()} deg)")  # fmt: skip
    st = twin_statics(design, servo_angles_rad=angles, twin=twin, q0=held.q)
    if not st.converged:
        from cauto_opt.errors import CautoOptError

        raise CautoOptError(f"the twin's neutral pose did not converge (residual {st.residual:.3g})")
    return NeutralPose(pretension_N=pre, q=st.q.copy(), servo_angles_rad=np.asarray(angles, float),
                       set_point_lengths_m=tendon_lengths_from_servo_angles(design, angles), tensions_N=st.tensions.copy(),
                       position_m=st.position.copy())  # fmt: skip


@dataclass(frozen=True)
class ExportedTwin:
    """An exported MJCF and what it starts at.

    Attributes
    ----------
    xml : str
        The MJCF text.
    neutral : NeutralPose
        Its start: keyframe 0, ``qpos0`` (axial slides) and ``ctrl = 0``.
    qpos0_offset_rad : float
        Largest ``|qpos0 - keyframe qpos|`` (the bending and twist hinges' neutral values, which
        ``qpos0`` cannot hold; 0 for a symmetric design) [rad].
    """

    xml: str
    neutral: NeutralPose
    qpos0_offset_rad: float


def export_mjcf(design: Design, spec: TwinSpec | None = None, pretension_N: float | None = None) -> ExportedTwin:
    """The MJCF ``cauto-opt twin export`` writes: servo-angle actuators, ``qpos0`` and keyframe at the neutral pose."""
    spec = spec or twin_spec(design)
    neutral = neutral_pose(design, spec, pretension_N)
    xml = build_mjcf(design, spec, neutral=neutral)
    model = compile_model(xml)
    return ExportedTwin(xml=xml, neutral=neutral, qpos0_offset_rad=float(np.max(np.abs(np.array(model.qpos0) - neutral.q))))
