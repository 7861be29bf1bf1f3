"""Linearised modes of the twin at a static equilibrium: frequencies, damping ratios, shapes.

At the equilibrium ``q*`` the twin is linearised as ``M dq'' + C dq' + K dq = 0`` with ``M`` from
``mj_fullM``, ``K = -df/dq`` and ``C = -df/dq'`` by central differences of MuJoCo's generalised
forces (springs, servos, gravity, damping: everything the simulation applies). The modes are the
eigenvalues ``lambda`` of the first-order system; for an under-damped mode the natural frequency is
``|lambda| / 2 pi`` and the damping ratio ``-Re(lambda) / |lambda|``. Over-damped pairs (real
eigenvalues: the high joint modes under stiffness-proportional damping) are counted, not listed.

Shape: the share of the mode's strain energy in bending, torsion and axial joints; for bending
modes the plane (x or y) and the number of sign changes of the joint bending along the chain
(0 = single arc, 1 = S shape, ...).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.linalg

from cauto_opt.analysis.modes import damped_modes
from cauto_opt.model.design import Design
from cauto_opt.twin.engine import Twin
from cauto_opt.twin.mjcf import twin_spec
from cauto_opt.twin.statics import TwinStatics, servo_held_angles, twin_statics

__all__ = ["Mode", "ModesResult", "twin_modes", "undamped_modes"]


@dataclass(frozen=True)
class Mode:
    """One under-damped mode."""

    frequency_Hz: float
    damped_frequency_Hz: float
    damping_ratio: float
    kind: str
    energy_share: dict[str, float]
    nodes: int
    joint_bending: np.ndarray = field(repr=False)
    tip_direction: np.ndarray = field(repr=False)


@dataclass(frozen=True)
class ModesResult:
    """Modes at an equilibrium (ascending natural frequency)."""

    modes: list[Mode]
    overdamped: int
    equilibrium: TwinStatics
    servo_angles_rad: np.ndarray | None
    mass: np.ndarray = field(repr=False)
    stiffness: np.ndarray = field(repr=False)
    damping: np.ndarray = field(repr=False)


def undamped_modes(stiffness: np.ndarray, mass: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``K phi = omega^2 M phi``: natural frequencies [Hz] (ascending; negative for unstable directions) and shapes."""
    w2, phi = scipy.linalg.eigh(0.5 * (stiffness + stiffness.T), 0.5 * (mass + mass.T))
    return np.sign(w2) * np.sqrt(np.abs(w2)) / (2.0 * math.pi), phi


def _describe(twin: Twin, shape: np.ndarray, tip_jac: np.ndarray) -> tuple[str, dict[str, float], int, np.ndarray, np.ndarray]:
    kj = twin.joint_stiffness
    energy = kj * shape**2
    total = float(np.sum(energy)) or 1.0
    groups = {"bending": twin.index(("bx", "by")), "torsion": twin.index("tw"), "axial": twin.index("ax")}
    share = {k: float(np.sum(energy[idx]) / total) for k, idx in groups.items()}
    kind = max(share, key=share.get)
    bx, by = shape[twin.index("bx")], shape[twin.index("by")]
    plane = bx if np.sum(bx**2) >= np.sum(by**2) else by
    if kind == "bending":
        kind = "bending about x" if plane is bx else "bending about y"
    big = plane[np.abs(plane) > 1e-3 * np.max(np.abs(plane))] if np.any(plane) else plane
    nodes = int(np.sum(np.diff(np.sign(big)) != 0)) if big.size else 0
    tip = tip_jac @ shape
    norm = np.linalg.norm(tip)
    return kind, share, nodes, plane / (np.max(np.abs(plane)) or 1.0), tip / norm if norm > 0 else tip


def twin_modes(
    design: Design,
    servo_angles_rad: Any = None,
    tensions: Any = None,
    pretension_N: float | None = None,
    payload_kg: float | None = None,
    gravity_m_s2: Any = None,
    twin: Twin | None = None,
) -> ModesResult:
    """Modes at the equilibrium under servo commands, fixed tensions, or (default) the servo-held straight pose.

    Parameters
    ----------
    servo_angles_rad : array_like, shape (n,), optional
        Servos hold these angles.
    tensions : array_like, shape (n,), optional
        Fixed tensions, servos off (no servo stiffness).
    pretension_N : float, optional
        Default case: the servos hold the straight pose with every tendon at this tension (default
        4 x ``tension_min_N``, as the trajectory commands).
    """
    import mujoco

    twin = twin or Twin(design, twin_spec(design, payload_kg=payload_kg, gravity_m_s2=gravity_m_s2))
    if tensions is not None:
        st = twin_statics(design, tensions=tensions, twin=twin)
        kwargs: dict[str, Any] = {"tensions": st.tensions, "actuators": False}
        angles = None
    else:
        if servo_angles_rad is None:
            pre = 4.0 * design.tension_min_N if pretension_N is None else float(pretension_N)
            servo_angles_rad, _ = servo_held_angles(design, np.full(design.n_tendons, pre), twin)
        angles = np.asarray(servo_angles_rad, float)
        st = twin_statics(design, servo_angles_rad=angles, twin=twin)
        from cauto_opt.model.servo import tendon_lengths_from_servo_angles

        kwargs = {"ctrl": tendon_lengths_from_servo_angles(design, angles), "actuators": True}
    q = st.q
    m_mat = twin.mass_matrix(q)
    k_mat = twin.stiffness(q, **kwargs)
    c_mat = twin.damping_matrix(q, **kwargs)
    twin.forward(q, **kwargs)
    jp = np.zeros((3, twin.nq))
    mujoco.mj_jac(twin.model, twin.data, jp, None, twin.data.xpos[twin.top_body], twin.top_body)
    found, over = damped_modes(m_mat, k_mat, c_mat)
    modes: list[Mode] = []
    for lj, shape in found:
        kind, share, nodes, joint, tip = _describe(twin, shape, jp)
        wn = abs(lj)
        modes.append(Mode(frequency_Hz=wn / (2 * math.pi), damped_frequency_Hz=abs(lj.imag) / (2 * math.pi),
                          damping_ratio=float(-lj.real / wn), kind=kind, energy_share=share, nodes=nodes,
                          joint_bending=joint, tip_direction=tip))  # fmt: skip
    return ModesResult(modes=modes, overdamped=over // 1, equilibrium=st, servo_angles_rad=angles, mass=m_mat, stiffness=k_mat, damping=c_mat)
