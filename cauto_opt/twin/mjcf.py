"""MJCF (MuJoCo XML) of a torso design: the digital twin's physics model.

Geometry (the ``vertebrae`` backbone model, built by the physics engine instead of by hand)
-----------------------------------------------------------------------------------------
* N = ``design.vertebra_count`` vertebra disks above the base. Disk 0 is the base frame {S0}
  (body ``disk0``, fixed to the world); disk N is {S} (body ``disk{N}``). On the straight backbone
  disk k sits at height ``k h``, ``h = ell / N``.
* Joint k (between disks k-1 and k) sits midway, ``h/2`` below disk k, and is four MuJoCo joints:
  hinge ``j{k}_bx`` about local x, hinge ``j{k}_by`` about local y, hinge ``j{k}_tw`` about local z,
  slide ``j{k}_ax`` along local z. MuJoCo applies them one after the other in the order they are
  listed, :func:`joint_kinds`: x then y on odd joints, **y then x on even joints**, so the relative
  pose of disk k is ``Tz(h/2) Rx(a) Ry(b) Rz(c) Tz(s + h/2)`` (k odd) or ``Tz(h/2) Ry(b) Rx(a) Rz(c)
  Tz(s + h/2)`` (k even). Their stiffnesses are ``N k_b, N k_b, N k_t, N k_c``: N springs in series
  give the continuum values of the design. (A ball joint cannot be used: its stiffness is isotropic.)
* Why the alternation: the vertebra model (:mod:`cauto_opt.model.vertebrae`) rotates each joint by
  its bending vector ``v`` (the rotation by ``|v|`` about ``(-v_y, v_x, 0)``, energy ``N k_b |v|^2 /
  2``) and then twists it by ``tau``. A hinge pair is another chart of the same rotations:
  ``Rx(a) Ry(b) = exp(a, b, +a b / 2) + O(3)`` (Baker-Campbell-Hausdorff), a twist ``a b / 2`` that
  the twist spring does not see, and ``Ry(b) Rx(a)`` has ``-a b / 2``. With one order everywhere
  these twists add up along the chain; alternating the order makes each even joint undo the twist
  of the odd one below it, so what is left of the chart difference is the twist of single disks and
  the higher-order terms (the kinematics, tendons and gravity are MuJoCo's own either way). Joint
  values in the model's terms: ``v = (b, -a)`` and ``tau = c + a b / 2`` (odd k) or ``c - a b / 2``
  (even k) up to third-order terms; exactly ``v = (b, -a)``, ``tau = c`` when ``a b = 0`` (bending
  in a plane of the axes). :func:`cauto_opt.twin.engine.configuration_from_transform` reads poses
  of {S} without any chart.
* Tendon i (spatial tendon ``tendon{i}``, 1-based) passes through site ``t{i}_d{k}`` on every
  disk k at radius r and angle alpha_i; its length is the sum of the straight chords.
* Disk masses ``vertebra_mass_kg`` (uniform thin disks of radius :data:`DISK_RADIUS_FACTOR` r and
  thickness :data:`DISK_THICKNESS_M`: an assumption, the design has no vertebra inertia). With a zero
  vertebra mass the disks get :data:`MASSLESS_DISK_KG` and full gravity compensation (MuJoCo needs a
  positive mass on moving bodies), so they carry no weight.
* The carried mass is body ``carried``, welded to disk N at ``carried_com_m`` with the principal
  inertia ``carried_inertia_kg_m2`` (axes of {S}).
* Servo i is the position actuator ``servo{i}`` on the length of tendon i: ``force = kp (ctrl -
  length) - kv d(length)/dt`` clamped to ``[-tension_max_N, 0]`` (pull only; tension = -force).
  ``ctrl`` is the commanded tendon length [m] (:func:`cauto_opt.model.servo.tendon_lengths_from_servo_angles`).
  ``kp`` is the servo loop (``servo_stiffness_Nm_per_rad / spool_radius_m^2`` at the tendon) in
  series with the tendon and spool (``tendon_stiffness_N_per_m``, ``inf`` = rigid).
* Exported model (:func:`build_mjcf` with a :class:`NeutralPose`, what ``cauto-opt twin export``
  writes, :mod:`cauto_opt.twin.export`): it opens standing. MuJoCo starts every simulation (and its
  viewer) at ``qpos0`` with ``ctrl = 0``; a tendon-length actuator would clamp ``ctrl = 0`` to the
  shortest commandable length and pull with ``tension_max_N``. So the exported actuators are
  ``servo{i}_angle_from_neutral_rad``: ``ctrl`` is servo i's angle minus its neutral set point [rad]
  (a ``general`` actuator ``force = -kp s_i rho ctrl + kp L_i - kp length - kv d(length)/dt``: the
  same force as the position actuator at the commanded length ``L_i - s_i rho ctrl``), ``ctrlrange``
  the servo range about that set point, so ``ctrl = 0`` holds the neutral pretensioned pose.
  ``qpos0`` is moved there too: MJCF has no initial state, but a joint's ``ref`` is its ``qpos0``
  and the joint moves the body by ``qpos - ref``. Each body is written where the neutral axial
  slide puts it (``h + s_k`` above its parent, its joints' anchor ``h/2 + s_k`` below it) with
  ``ref = s_k`` on its slide, which leaves the kinematics the same function of ``qpos`` (``qpos`` and
  ``springref = 0`` keep their meaning) and starts the torso at the neutral compression. The bending
  and twist hinges keep ``ref = 0`` (a shifted hinge reference would change the chart); they are 0
  at the neutral pose of a design with equally spaced tendons and the carried mass on the axis, and
  the keyframe ``neutral`` holds the exact pose in every case (``mj_resetDataKeyframe(m, d, 0)``,
  the viewer's "Load key").
* Damping is stiffness-proportional (Rayleigh ``C = beta K``) on every joint and on the servo
  springs (``kv = beta kp``), with beta chosen so that the first bending mode of the upright torso
  (bare backbone plus the gravity of its masses, tendons slack) has damping ratio
  ``structural_damping_ratio``. High modes are then over-damped, which keeps 1 ms steps stable with
  the ``implicitfast`` integrator.
* IMU: site ``imu`` at the origin of {S} (on disk N) with sensors ``imu_quat`` (framequat, world =
  {S0}), ``imu_gyro`` (rad/s, site axes) and ``imu_acc`` (m/s^2, site axes, reads +g at rest);
  plus ``top_pos`` (framepos of {S}) and ``servo{i}_force`` (actuator force = -tension [N]).

The world frame is {S0}; gravity is ``(0, 0, -g)`` unless given (a tilted base).
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from cauto_opt.errors import CautoOptError, InputError
from cauto_opt.model.design import STANDARD_GRAVITY_M_S2, Design
from cauto_opt.model.servo import servo_angle_limits_rad, tendon_lengths_from_servo_angles
from cauto_opt.model.statics import check_payload_kg

__all__ = [
    "DISK_RADIUS_FACTOR",
    "DISK_THICKNESS_M",
    "JOINT_KINDS",
    "MASSLESS_DISK_KG",
    "NEUTRAL_KEYFRAME",
    "NeutralPose",
    "SimulationError",
    "TIMESTEP_S",
    "Twin",
    "TwinSpec",
    "actuator_names",
    "build_mjcf",
    "commanded_length_range_m",
    "compile_model",
    "joint_kinds",
    "servo_linear_stiffness_N_per_m",
    "tendon_servo_stiffness_N_per_m",
    "twin_spec",
]

#: Simulation time step [s].
TIMESTEP_S = 1e-3
#: Visual/inertial disk radius as a multiple of the tendon radius (assumed).
DISK_RADIUS_FACTOR = 1.25
#: Vertebra disk thickness [m] (assumed; inertia only).
DISK_THICKNESS_M = 0.004
#: Mass given to disks of a design with ``vertebra_mass_kg = 0`` [kg] (gravity-compensated).
MASSLESS_DISK_KG = 1e-5
#: Joint kinds of every vertebra joint (the order MuJoCo applies them in on odd joints; see :func:`joint_kinds`).
JOINT_KINDS = ("bx", "by", "tw", "ax")


def joint_kinds(k: int) -> tuple[str, str, str, str]:
    """Kinds of joint ``k`` (1-based) in the order MuJoCo applies them (and ``qpos`` holds them).

    Odd joints bend about x then y, even joints about y then x (see the module docstring).
    """
    return JOINT_KINDS if k % 2 else (JOINT_KINDS[1], JOINT_KINDS[0], *JOINT_KINDS[2:])

_MIN_INERTIA = 1e-12
_AXES = {"bx": "1 0 0", "by": "0 1 0", "tw": "0 0 1", "ax": "0 0 1"}


def servo_linear_stiffness_N_per_m(design: Design) -> float:
    """Servo position-loop stiffness seen at the tendon: ``k_servo / rho^2`` [N/m]."""
    return design.servo_stiffness_Nm_per_rad / design.spool_radius_m**2


def tendon_servo_stiffness_N_per_m(design: Design) -> float:
    """Servo loop in series with tendon + spool elasticity [N/m] (the actuators' ``kp``)."""
    ks = servo_linear_stiffness_N_per_m(design)
    kt = design.tendon_stiffness_N_per_m
    return ks if math.isinf(kt) else 1.0 / (1.0 / ks + 1.0 / kt)


@dataclass(frozen=True)
class TwinSpec:
    """Everything the MJCF needs besides the design (loads and options of one twin).

    Attributes
    ----------
    payload_kg : float
        Carried mass [kg] (default in :func:`twin_spec`: the design's).
    gravity_m_s2 : tuple of float, shape (3,)
        Gravity in {S0} [m/s^2].
    damping_beta_s : float
        Stiffness-proportional damping coefficient beta [s] (``C = beta K``).
    """

    payload_kg: float
    gravity_m_s2: tuple[float, float, float]
    damping_beta_s: float


#: Name of the exported model's keyframe at the neutral pretensioned pose (keyframe 0).
NEUTRAL_KEYFRAME = "neutral"


@dataclass(frozen=True)
class NeutralPose:
    """The neutral pretensioned pose the exported model starts at (:func:`cauto_opt.twin.export.neutral_pose`).

    Attributes
    ----------
    pretension_N : float
        Tension every tendon is pretensioned with on the straight torso [N].
    q : ndarray, shape (4N,)
        The servo-held equilibrium (``qpos`` of the twin, see :mod:`cauto_opt.twin.engine`).
    servo_angles_rad : ndarray, shape (n,)
        Servo angles that hold it [rad] (the set points ``ctrl = 0`` stands for).
    set_point_lengths_m : ndarray, shape (n,)
        Tendon lengths those servo angles command [m].
    tensions_N : ndarray, shape (n,)
        Tendon tensions at the equilibrium [N].
    position_m : ndarray, shape (3,)
        Origin of {S} in {S0} [m].
    """

    pretension_N: float
    q: np.ndarray
    servo_angles_rad: np.ndarray
    set_point_lengths_m: np.ndarray
    tensions_N: np.ndarray
    position_m: np.ndarray


def _fmt(v: Any) -> str:
    arr = np.atleast_1d(np.asarray(v, float))
    return " ".join(f"{x:.17g}" for x in arr)


def _disk_inertia(mass: float, radius: float) -> tuple[float, float, float]:
    t = DISK_THICKNESS_M
    ixx = mass * (3 * radius**2 + t**2) / 12.0
    return (ixx, ixx, mass * radius**2 / 2.0)


def build_mjcf(design: Design, spec: TwinSpec | None = None, neutral: NeutralPose | None = None) -> str:
    """MJCF text of the twin of ``design`` (see the module docstring for what it contains).

    Parameters
    ----------
    design : Design
    spec : TwinSpec, optional
        Payload, gravity and damping; default :func:`twin_spec` of the design.
    neutral : NeutralPose, optional
        The exported model's start (same physics): servo-angle actuators relative to its set
        points, ``qpos0`` at its axial compression and the keyframe :data:`NEUTRAL_KEYFRAME`.
        Without it, tendon-length actuators ``servo{i}`` (what the twin's own code commands).
    """
    spec = spec or twin_spec(design)
    n_v = design.vertebra_count
    if neutral is not None and np.shape(neutral.q) != (4 * n_v,):
        raise InputError("neutral.q", np.shape(neutral.q), f"{4 * n_v} joint values (4 per vertebra joint)")
    # neutral axial slide of each joint k (0 without a neutral pose): body k moves up by it, its
    # joints' anchor down by it and the slide's ref is it (see the module docstring)
    slide = [0.0 if neutral is None else float(neutral.q[4 * (k - 1) + joint_kinds(k).index("ax")]) for k in range(1, n_v + 1)]
    h = design.backbone_length_m / n_v
    r = design.tendon_radius_m
    alphas = design.tendon_angles_rad
    beta = spec.damping_beta_s
    stiff = {
        "bx": n_v * design.bending_stiffness_Nm_per_rad,
        "by": n_v * design.bending_stiffness_Nm_per_rad,
        "tw": n_v * design.torsional_stiffness_Nm_per_rad,
        "ax": n_v * design.axial_stiffness_N_per_m,
    }
    disk_r = DISK_RADIUS_FACTOR * r
    massless = design.vertebra_mass_kg <= 0.0
    m_disk = MASSLESS_DISK_KG if massless else design.vertebra_mass_kg

    root = ET.Element("mujoco", model=f"cauto_twin_{design.name}")
    ET.SubElement(root, "compiler", angle="radian", autolimits="true")
    opt = ET.SubElement(root, "option", timestep=_fmt(TIMESTEP_S), integrator="implicitfast", gravity=_fmt(spec.gravity_m_s2))
    ET.SubElement(opt, "flag", contact="disable")
    ET.SubElement(root, "size", memory="2M")
    vis = ET.SubElement(root, "visual")
    ET.SubElement(vis, "global", offwidth="640", offheight="480")
    asset = ET.SubElement(root, "asset")
    ET.SubElement(asset, "material", name="disk", rgba="0.75 0.75 0.8 0.6")
    ET.SubElement(asset, "material", name="tendon", rgba="0.85 0.2 0.15 1")
    ET.SubElement(asset, "material", name="payload", rgba="0.3 0.5 0.8 0.35")
    world = ET.SubElement(root, "worldbody")
    ET.SubElement(world, "light", pos="0 -0.4 0.6", dir="0 0.6 -0.8", directional="true")
    ET.SubElement(world, "camera", name="side", pos="0 -0.45 0.12", xyaxes="1 0 0 0 0 1")

    def add_disk(body: ET.Element, k: int) -> None:
        ET.SubElement(body, "geom", name=f"disk{k}_geom", type="cylinder", size=_fmt([disk_r, DISK_THICKNESS_M / 2]),
                      material="disk", contype="0", conaffinity="0", mass="0")  # fmt: skip
        for i, a in enumerate(alphas, start=1):
            ET.SubElement(body, "site", name=f"t{i}_d{k}", pos=_fmt([r * math.cos(a), r * math.sin(a), 0.0]), size="0.002")

    base = ET.SubElement(world, "body", name="disk0", pos="0 0 0")
    add_disk(base, 0)
    parent = base
    for k in range(1, n_v + 1):
        s_k = slide[k - 1]
        body = ET.SubElement(parent, "body", name=f"disk{k}", pos=_fmt([0.0, 0.0, h + s_k]))
        if massless:
            body.set("gravcomp", "1")
        ET.SubElement(body, "inertial", pos="0 0 0", mass=_fmt(m_disk), diaginertia=_fmt(_disk_inertia(m_disk, disk_r)))
        for kind in joint_kinds(k):
            joint = ET.SubElement(body, "joint", name=f"j{k}_{kind}", type="slide" if kind == "ax" else "hinge",
                                  pos=_fmt([0.0, 0.0, -h / 2 - s_k]), axis=_AXES[kind], stiffness=_fmt(stiff[kind]),
                                  damping=_fmt(beta * stiff[kind]), springref="0", limited="false")  # fmt: skip
            if kind == "ax" and neutral is not None:
                joint.set("ref", _fmt(s_k))
        ET.SubElement(body, "geom", name=f"link{k}_geom", type="capsule", fromto=_fmt([0, 0, -h, 0, 0, 0]), size="0.003",
                      rgba="0.2 0.2 0.2 1", contype="0", conaffinity="0", mass="0")  # fmt: skip
        add_disk(body, k)
        parent = body
    top = parent
    ET.SubElement(top, "site", name="imu", pos="0 0 0", size="0.006", rgba="0 0.8 0 1")
    if spec.payload_kg > 0.0:
        carried = ET.SubElement(top, "body", name="carried", pos=_fmt(design.carried_com_m))
        inertia = [max(v, _MIN_INERTIA) for v in design.carried_inertia_kg_m2]
        if spec.payload_kg != design.carried_mass_kg and design.carried_mass_kg > 0.0:
            inertia = [v * spec.payload_kg / design.carried_mass_kg for v in inertia]
        ET.SubElement(carried, "inertial", pos="0 0 0", mass=_fmt(spec.payload_kg), diaginertia=_fmt(inertia))
        ET.SubElement(carried, "geom", name="carried_geom", type="sphere", size="0.03", material="payload",
                      contype="0", conaffinity="0", mass="0")  # fmt: skip

    tendon = ET.SubElement(root, "tendon")
    for i in range(1, design.n_tendons + 1):
        sp = ET.SubElement(tendon, "spatial", name=f"tendon{i}", width="0.001", material="tendon")
        for k in range(n_v + 1):
            ET.SubElement(sp, "site", site=f"t{i}_d{k}")

    kp = tendon_servo_stiffness_N_per_m(design)
    act = ET.SubElement(root, "actuator")
    names = actuator_names(design, neutral is not None)
    if neutral is None:
        lo, hi = commanded_length_range_m(design)
        for i, name in enumerate(names):
            ET.SubElement(act, "position", name=name, tendon=f"tendon{i + 1}", kp=_fmt(kp), kv=_fmt(beta * kp),
                          ctrlrange=_fmt([lo[i], hi[i]]), forcerange=_fmt([-design.tension_max_N, 0.0]))  # fmt: skip
    else:
        a_lo, a_hi = servo_angle_limits_rad(design)
        rho = design.spool_radius_m
        act.append(ET.Comment(f" ctrl of servoN_angle_from_neutral_rad: servo angle minus its neutral set point [rad]; ctrl = 0 "
                              f"holds the neutral pose pretensioned with {neutral.pretension_N:g} N per tendon (qpos0; the exact "
                              f"pose is keyframe '{NEUTRAL_KEYFRAME}', mj_resetDataKeyframe(m, d, 0)) "))  # fmt: skip
        for i, name in enumerate(names):
            a_n, l_n, s_i = float(neutral.servo_angles_rad[i]), float(neutral.set_point_lengths_m[i]), float(design.servo_directions[i])
            ET.SubElement(act, "general", name=name, tendon=f"tendon{i + 1}", gaintype="fixed", gainprm=_fmt(-kp * s_i * rho),
                          biastype="affine", biasprm=_fmt([kp * l_n, -kp, -beta * kp]), ctrlrange=_fmt([a_lo - a_n, a_hi - a_n]),
                          forcerange=_fmt([-design.tension_max_N, 0.0]))  # fmt: skip
        keyframe = ET.SubElement(root, "keyframe")
        ET.SubElement(keyframe, "key", name=NEUTRAL_KEYFRAME, time="0", qpos=_fmt(neutral.q), qvel=_fmt(np.zeros(4 * n_v)),
                      ctrl=_fmt(np.zeros(design.n_tendons)))  # fmt: skip

    sensor = ET.SubElement(root, "sensor")
    ET.SubElement(sensor, "framequat", name="imu_quat", objtype="site", objname="imu")
    ET.SubElement(sensor, "gyro", name="imu_gyro", site="imu")
    ET.SubElement(sensor, "accelerometer", name="imu_acc", site="imu")
    ET.SubElement(sensor, "framepos", name="top_pos", objtype="site", objname="imu")
    for i, name in enumerate(names, start=1):
        ET.SubElement(sensor, "actuatorfrc", name=f"servo{i}_force", actuator=name)
    ET.indent(root)
    return ET.tostring(root, encoding="unicode") + "\n"


def actuator_names(design: Design, servo_angles: bool) -> list[str]:
    """Actuator names: ``servo{i}`` (``ctrl`` = commanded tendon length [m]) or, in the exported model,
    ``servo{i}_angle_from_neutral_rad`` (``ctrl`` = servo angle minus its neutral set point [rad])."""
    suffix = "_angle_from_neutral_rad" if servo_angles else ""
    return [f"servo{i}{suffix}" for i in range(1, design.n_tendons + 1)]


def commanded_length_range_m(design: Design) -> tuple[np.ndarray, np.ndarray]:
    """Tendon lengths the servos can command over their range [m], each shape (n,)."""
    a_lo, a_hi = servo_angle_limits_rad(design)
    n = design.n_tendons
    ends = tendon_lengths_from_servo_angles(design, np.array([np.full(n, a_lo), np.full(n, a_hi)]))
    return np.min(ends, axis=0), np.max(ends, axis=0)


def compile_model(xml: str) -> Any:
    """``mujoco.MjModel`` from MJCF text (an :class:`InputError` if MuJoCo refuses it)."""
    import mujoco

    try:
        return mujoco.MjModel.from_xml_string(xml)
    except ValueError as e:
        raise InputError("design", "twin MJCF", f"a design MuJoCo accepts ({str(e).splitlines()[0]})") from None


def _gravity_of(gravity_m_s2: Any) -> tuple[float, float, float]:
    g = (0.0, 0.0, -STANDARD_GRAVITY_M_S2) if gravity_m_s2 is None else tuple(float(x) for x in np.asarray(gravity_m_s2, float).reshape(3))
    if not all(math.isfinite(x) for x in g):
        raise InputError("gravity_m_s2", list(g), "3 finite numbers, m/s^2")
    return g  # type: ignore[return-value]


def twin_spec(
    design: Design, payload_kg: float | None = None, gravity_m_s2: Any = None, damping_beta_s: float | None = None
) -> TwinSpec:
    """Loads and damping of a twin; beta from the first bending mode unless given.

    beta is computed once for the design's own load (carried mass, standard upright gravity), so
    twins of one design with other payloads share the same damping matrix (a physical property of
    the backbone, not of the load).
    """
    payload = design.carried_mass_kg if payload_kg is None else check_payload_kg(payload_kg)
    g = _gravity_of(gravity_m_s2)
    if damping_beta_s is None:
        damping_beta_s = damping_beta(design)
    return TwinSpec(payload_kg=payload, gravity_m_s2=g, damping_beta_s=float(damping_beta_s))


def damping_beta(design: Design) -> float:
    """beta [s] that gives the first bending mode of the upright torso ``structural_damping_ratio``.

    With the undamped mode phi (M-normalised, ``phi^T K phi = omega^2``) of ``K = K_joints +
    K_gravity`` and ``C = beta K_joints``, the modal damping ratio is ``beta phi^T K_joints phi / (2
    omega)``. If gravity makes the upright pose unstable, ``K_joints`` alone defines the mode.
    """
    zeta = design.structural_damping_ratio
    if zeta == 0.0:
        return 0.0
    spec = TwinSpec(payload_kg=design.carried_mass_kg, gravity_m_s2=(0.0, 0.0, -STANDARD_GRAVITY_M_S2), damping_beta_s=0.0)
    twin = Twin(design, spec)
    m_mat = twin.mass_matrix(np.zeros(twin.nq))
    k_tot = twin.stiffness(np.zeros(twin.nq), actuators=False)
    k_j = np.diag(twin.joint_stiffness)
    omega2, phi = _generalised_eig(k_tot, m_mat)
    if omega2[0] <= 0.0:
        omega2, phi = _generalised_eig(k_j, m_mat)
    # the lowest bending mode (x and y are degenerate; both have the same ratio)
    bend = np.array([np.sum(np.abs(phi[twin.index(("bx", "by")), j])) > 0.5 * np.sum(np.abs(phi[:, j])) for j in range(phi.shape[1])])
    j = int(np.flatnonzero(bend)[0]) if np.any(bend) else 0
    omega = math.sqrt(omega2[j])
    return float(2.0 * zeta * omega / float(phi[:, j] @ k_j @ phi[:, j]))


def _generalised_eig(k: np.ndarray, m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Eigenpairs of ``K phi = omega^2 M phi`` (ascending), M-normalised."""
    from scipy.linalg import eigh

    ks = 0.5 * (k + k.T)
    w, v = eigh(ks, 0.5 * (m + m.T))
    return w, v


# --------------------------------------------------------------------------------------------------
# The compiled twin

#: Central-difference steps of the stiffness: hinges [rad], slides [m].
_FD_STEP_HINGE = 1e-6
_FD_STEP_SLIDE = 1e-8


class SimulationError(CautoOptError):
    """MuJoCo reported a numerical problem (it would otherwise silently reset the state)."""


class Twin:
    """A compiled twin of one design and load.

    Parameters
    ----------
    design : Design
    spec : TwinSpec, optional
        Payload, gravity and damping (default :func:`twin_spec`).
    """

    def __init__(self, design: Design, spec: TwinSpec | None = None) -> None:
        import mujoco

        self._mj = mujoco
        self.design = design
        self.spec = spec or twin_spec(design)
        self.xml = build_mjcf(design, self.spec)
        self.model = compile_model(self.xml)
        self.data = mujoco.MjData(self.model)
        self.nq = int(self.model.nv)
        self.n_vertebrae = design.vertebra_count
        self.n_tendons = design.n_tendons
        self.joint_stiffness = np.array(self.model.jnt_stiffness, float)
        self.top_body = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, f"disk{self.n_vertebrae}")
        self.disk_bodies = [mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, f"disk{k}") for k in range(self.n_vertebrae + 1)]
        #: Kind (``"bx"``, ``"by"``, ``"tw"``, ``"ax"``) of every entry of ``q``, (nq,), from the joint names.
        self.kinds = tuple(mujoco.mj_id2name(self.model, mujoco.mjtObj.mjOBJ_JOINT, j).rsplit("_", 1)[1] for j in range(self.model.njnt))
        self._fd_steps = np.array([_FD_STEP_SLIDE if kind == "ax" else _FD_STEP_HINGE for kind in self.kinds])
        self._sensor = {
            name: (int(self.model.sensor_adr[i]), int(self.model.sensor_dim[i]))
            for i in range(self.model.nsensor)
            if (name := mujoco.mj_id2name(self.model, mujoco.mjtObj.mjOBJ_SENSOR, i))
        }

    # ------------------------------------------------------------------ indices
    def index(self, kinds: str | Sequence[str]) -> np.ndarray:
        """Indices into ``q`` of the joints of the given kinds (``"bx"``, ``"by"``, ``"tw"``, ``"ax"``)."""
        kinds = (kinds,) if isinstance(kinds, str) else tuple(kinds)
        return np.array([j for j in range(self.nq) if self.kinds[j] in kinds], dtype=int)

    # ------------------------------------------------------------------ evaluation
    def set_actuation(self, enabled: bool) -> None:
        """Enable or disable the servo actuators (disabled: fixed tendon tensions only)."""
        bit = int(self._mj.mjtDisableBit.mjDSBL_ACTUATION)
        if enabled:
            self.model.opt.disableflags &= ~bit
        else:
            self.model.opt.disableflags |= bit

    def check_warnings(self, where: str = "") -> None:
        """Raise :class:`SimulationError` if MuJoCo flagged a numerical problem since the last reset."""
        names = ("mjWARN_BADQPOS", "mjWARN_BADQVEL", "mjWARN_BADQACC", "mjWARN_BADCTRL")
        for name in names:
            w = self.data.warning[int(getattr(self._mj.mjtWarning, name))]
            if w.number > 0:
                raise SimulationError(f"MuJoCo warning {name} at {where or f't = {self.data.time:.4f} s'} (the state was reset)")

    def forward(
        self,
        q: Any,
        qd: Any = None,
        ctrl: Any = None,
        tensions: Any = None,
        wrench: Any = None,
        actuators: bool = True,
    ) -> np.ndarray:
        """Run ``mj_forward`` at ``(q, qd)`` and return the generalised force ``f`` (nq,).

        Parameters
        ----------
        q, qd : array_like, shape (nq,)
        ctrl : array_like, shape (n,), optional
            Commanded tendon lengths [m] (with ``actuators``).
        tensions : array_like, shape (n,), optional
            Fixed tendon tensions [N] (dead loads on the tendon lengths).
        wrench : array_like, shape (6,), optional
            Force and moment at the origin of {S}, components in {S0} [N, N m].
        actuators : bool
            Whether the servos act.
        """
        mj, m, d = self._mj, self.model, self.data
        d.qpos[:] = q
        d.qvel[:] = 0.0 if qd is None else qd
        if ctrl is not None:
            d.ctrl[:] = ctrl
        self.set_actuation(actuators)
        d.qfrc_applied[:] = 0.0
        mj.mj_forward(m, d)
        extra = np.zeros(self.nq)
        if tensions is not None:
            extra -= self.tendon_jacobian().T @ np.asarray(tensions, float)
        if wrench is not None:
            w = np.asarray(wrench, float)
            jp, jr = np.zeros((3, self.nq)), np.zeros((3, self.nq))
            mj.mj_jac(m, d, jp, jr, d.xpos[self.top_body], self.top_body)
            extra += jp.T @ w[:3] + jr.T @ w[3:]
        self.check_warnings("forward evaluation")
        act = d.qfrc_actuator if actuators else 0.0
        return np.array(d.qfrc_passive + act - d.qfrc_bias) + extra

    def tendon_jacobian(self) -> np.ndarray:
        """``d l / d q`` at the last evaluated state, shape (n, nq)."""
        return np.array(self.data.ten_J).reshape(self.n_tendons, self.nq)

    def stiffness(self, q: Any, **kwargs: Any) -> np.ndarray:
        """``K = -d f / d q`` by central differences at ``qd = 0`` (same keywords as :meth:`forward`), (nq, nq)."""
        q = np.asarray(q, float)
        k = np.empty((self.nq, self.nq))
        for j in range(self.nq):
            e = np.zeros(self.nq)
            e[j] = self._fd_steps[j]
            k[:, j] = -(self.forward(q + e, **kwargs) - self.forward(q - e, **kwargs)) / (2.0 * e[j])
        self.forward(q, **kwargs)
        return k

    def damping_matrix(self, q: Any, **kwargs: Any) -> np.ndarray:
        """``C = -d f / d qd`` at ``qd = 0`` by central differences, (nq, nq)."""
        q = np.asarray(q, float)
        c = np.empty((self.nq, self.nq))
        step = 1e-6
        for j in range(self.nq):
            e = np.zeros(self.nq)
            e[j] = step
            c[:, j] = -(self.forward(q, qd=e, **kwargs) - self.forward(q, qd=-e, **kwargs)) / (2.0 * step)
        self.forward(q, **kwargs)
        return c

    def mass_matrix(self, q: Any) -> np.ndarray:
        """Joint-space inertia ``M(q)`` (``mj_fullM``), (nq, nq)."""
        self.forward(q, actuators=False)
        out = np.zeros((self.nq, self.nq))
        self._mj.mj_fullM(self.model, self.data, out)
        return out

    # ------------------------------------------------------------------ read-outs (after forward/step)
    def top_transform(self) -> np.ndarray:
        """Pose of {S} (disk N) in {S0} at the last evaluated state, (4, 4) [m]."""
        t = np.eye(4)
        t[:3, :3] = np.array(self.data.xmat[self.top_body]).reshape(3, 3)
        t[:3, 3] = self.data.xpos[self.top_body]
        return t

    def disk_rotations(self) -> np.ndarray:
        """Orientation of every disk 0..N, (N + 1, 3, 3)."""
        return np.array([np.array(self.data.xmat[b]).reshape(3, 3) for b in self.disk_bodies])

    def joint_bending_deg(self) -> np.ndarray:
        """Bending angle of every joint (angle between the z axes of disks k-1 and k) [deg], (N,)."""
        z = self.disk_rotations()[:, :, 2]
        cosang = np.clip(np.sum(z[:-1] * z[1:], axis=1), -1.0, 1.0)
        return np.degrees(np.arccos(cosang))

    def tendon_lengths(self) -> np.ndarray:
        """Geometric tendon lengths [m], (n,)."""
        return np.array(self.data.ten_length)

    def servo_tensions(self) -> np.ndarray:
        """Tensions the servos pull with (``-actuator_force``) [N], (n,)."""
        return np.maximum(-np.array(self.data.actuator_force), 0.0) + 0.0

    def sensor(self, name: str) -> np.ndarray:
        """Value of sensor ``name`` (``imu_quat``, ``imu_gyro``, ``imu_acc``, ``top_pos``)."""
        adr, dim = self._sensor[name]
        return np.array(self.data.sensordata[adr : adr + dim])
