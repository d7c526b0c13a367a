"""The robot as data: limits, velocity bounds, kinematics and dynamics of a Franka arm.

Every number comes from a config file (``configs/fr3.toml``, ``configs/panda.toml``),
which cites the table of the FCI specification it was copied from. Each limit is held
here once and consumed by the per-tick QP (``qpik.stream``), the offline NLP
(``qpik.offline``) and the validator (``qpik.check``).

Two views of every limit exist:

* ``spec``: the numbers the robot itself checks (the validator judges against these);
* ``safe``: the numbers qpik's controllers enforce, kept below the spec by the config's
  margins: ``limit_safe = limit * (1 - relative) - absolute`` for rate limits, and
  ``position_margin`` (rad) inside each joint position limit.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, replace
from functools import cached_property
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from qpik.errors import ConfigError

if TYPE_CHECKING:
    from qpik.collision import CapsuleModel
    from qpik.kinematics import Kinematics

CONFIG_DIR = Path(__file__).resolve().parent.parent / "configs"
DOF = 7


@dataclass(frozen=True)
class JointLimits:
    """Per-joint limits, arrays of shape (7,). Units: rad, rad/s, rad/s², rad/s³, Nm, Nm/s."""

    position_min: np.ndarray
    position_max: np.ndarray
    velocity_max: np.ndarray
    acceleration_max: np.ndarray
    jerk_max: np.ndarray
    torque_max: np.ndarray
    torque_rate_max: np.ndarray


@dataclass(frozen=True)
class CartesianLimits:
    """End-effector limits. Translation on the norm of the linear vector (m/s, m/s², m/s³);
    rotation on the norm of the angular vector (rad/s, rad/s², rad/s³); elbow on joint 3
    when used as the elbow signal (rad/s, rad/s², rad/s³)."""

    translation_velocity_max: float
    translation_acceleration_max: float
    translation_jerk_max: float
    rotation_velocity_max: float
    rotation_acceleration_max: float
    rotation_jerk_max: float
    elbow_velocity_max: float
    elbow_acceleration_max: float
    elbow_jerk_max: float


ROOT_FLOOR = 1e-18  # (rad/s)²: floor of the square root's argument in the symbolic bounds (VelocityBoundModel)


@dataclass(frozen=True)
class VelocityBoundModel:
    """The FCI velocity bounds as a function of joint position.

    ``kind == "position_dependent"`` (FR3, spec section "Important")::

        upper_i(q) = min(cap_i, max(0, -offset_i + sqrt(max(0, gain_i (upper_ref_i - q_i)))))
        lower_i(q) = max(-cap_i, min(0, offset_i - sqrt(max(0, gain_i (q_i - lower_ref_i)))))

    ``kind == "constant"`` (Panda): ``[-cap, cap]`` with cap the joint velocity limit.
    ``shrink`` (rad/s, per joint) is subtracted from both bounds towards zero.
    """

    kind: str
    cap: np.ndarray
    offset: np.ndarray
    gain: np.ndarray
    upper_reference: np.ndarray
    lower_reference: np.ndarray
    shrink: np.ndarray

    def __call__(self, q: Any) -> tuple[Any, Any]:
        """(lower, upper) velocity bounds at ``q``: numpy (…, 7) arrays or a CasADi 7-vector."""
        if isinstance(q, np.ndarray):
            return self._numpy(q)
        sqrt, fmin, fmax, const = _math_for(q)
        cap, shrink = const(self.cap), const(self.shrink)
        if self.kind == "constant":
            zero = q * 0
            return zero - cap + shrink, zero + cap - shrink
        offset, gain = const(self.offset), const(self.gain)
        # √ under a floor of ROOT_FLOOR, not 0: √ has an infinite slope at 0, and where fmax
        # clamps (beyond the reference point, outside the joint range) the chain rule gives
        # 0·∞ = NaN in the optimiser's Jacobian; the floor changes the bound by ≤ 1e-9 rad/s
        # there and nothing anywhere else
        upper = fmin(cap, fmax(0, -offset + sqrt(fmax(ROOT_FLOOR, gain * (const(self.upper_reference) - q)))))
        lower = fmax(-cap, fmin(0, offset - sqrt(fmax(ROOT_FLOOR, gain * (q - const(self.lower_reference))))))
        return fmin(0, lower + shrink), fmax(0, upper - shrink)

    def _numpy(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The same formulas on numpy arrays (the per-tick path: fewer temporaries)."""
        if self.kind == "constant":
            bound = np.broadcast_to(self.cap - self.shrink, q.shape).copy()
            return -bound, bound
        upper = np.sqrt(np.maximum(0.0, self.gain * (self.upper_reference - q)))
        upper -= self.offset
        np.clip(upper, 0.0, self.cap, out=upper)
        upper -= self.shrink
        lower = np.sqrt(np.maximum(0.0, self.gain * (q - self.lower_reference)))
        np.subtract(self.offset, lower, out=lower)
        np.clip(lower, -self.cap, 0.0, out=lower)
        lower += self.shrink
        return np.minimum(lower, 0.0, out=lower), np.maximum(upper, 0.0, out=upper)


def _math_for(x: Any):
    """sqrt, min, max and a constant-lifter that work on numpy arrays or CasADi symbols."""
    if type(x).__module__.startswith("casadi"):
        import casadi

        return casadi.sqrt, casadi.fmin, casadi.fmax, lambda c: casadi.DM(np.asarray(c, dtype=float))
    return np.sqrt, np.minimum, np.maximum, lambda c: np.asarray(c, dtype=float)


@dataclass(frozen=True)
class Tool:
    """A tool frame on the flange: ``T_flange_tool = Trans(xyz) · RotZYX(rpy)``."""

    name: str
    xyz: np.ndarray
    rpy: np.ndarray
    payload: str | None

    @property
    def transform(self) -> np.ndarray:
        return homogeneous(rpy_matrix(self.rpy), self.xyz)


@dataclass(frozen=True)
class LinkInertial:
    """Mass (kg), centre of mass (m) and inertia about it (kg m², [ixx ixy ixz iyy iyz izz])."""

    name: str
    mass: float
    com: np.ndarray
    inertia: np.ndarray

    @property
    def inertia_matrix(self) -> np.ndarray:
        xx, xy, xz, yy, yz, zz = self.inertia
        return np.array([[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]])


@dataclass(frozen=True)
class DH:
    """Craig (modified) DH rows: ``^{i-1}T_i = RotX(alpha_i) TransX(a_i) TransZ(d_i) RotZ(q_i)``."""

    a: np.ndarray
    d: np.ndarray
    alpha: np.ndarray
    flange_d: float

    def joint_placement(self, i: int) -> np.ndarray:
        """The fixed part of ^{i-1}T_i (before RotZ(q_i)), 4×4."""
        ca, sa = np.cos(self.alpha[i]), np.sin(self.alpha[i])
        rot = np.array([[1.0, 0.0, 0.0], [0.0, ca, -sa], [0.0, sa, ca]])
        return homogeneous(rot, np.array([self.a[i], 0.0, 0.0]) + rot @ np.array([0.0, 0.0, self.d[i]]))

    @property
    def elbow_flip(self) -> float:
        """Joint-4 angle of the fully stretched arm: atan(d5/a4) + atan(d3/a4) − π (rad)."""
        return float(np.arctan(self.d[4] / self.a[3]) + np.arctan(self.d[2] / self.a[3]) - np.pi)


@dataclass(frozen=True)
class Margins:
    """Distance kept below the spec: absolute (each limit's unit), relative (fraction of
    rate limits), position (rad inside each joint position limit), and the distances (m)
    the controllers keep between capsules (``self_collision``) and to obstacles (``scene``);
    the validator judges contact (distance ≤ 0) itself."""

    absolute: float
    relative: float
    position: float
    self_collision: float = 0.0  # m kept between checked capsule pairs by the controllers
    scene: float = 0.0  # m kept between the capsules and the scene's obstacles by the controllers

    def shrink(self, limit: np.ndarray | float) -> np.ndarray | float:
        return limit * (1.0 - self.relative) - self.absolute


@dataclass(frozen=True)
class RestTolerance:
    """A command counts as at rest when |dq| ≤ velocity (rad/s) and |ddq| ≤ acceleration (rad/s²)."""

    velocity: float
    acceleration: float


class Robot:
    """A Franka arm: spec limits, safe (margined) limits, velocity bounds, FK, Jacobians,
    inverse dynamics. Load with ``Robot.load("fr3" | "panda" | path.toml)``."""

    def __init__(self, config: dict[str, Any], source: str, tool: str = "flange", urdf: str | None = None):
        self.source = source
        self.urdf = urdf
        try:
            self.name: str = config["name"]
            self.description: str = config.get("description", self.name)
            jl = config["joint_limits"]
            self.joint_limits = JointLimits(**{k: _vec(jl[k], f"joint_limits.{k}") for k in JointLimits.__dataclass_fields__})
            self.cartesian_limits = CartesianLimits(**{k: float(config["cartesian_limits"][k]) for k in CartesianLimits.__dataclass_fields__})
            vb = config["velocity_bounds"]
            kin = config["kinematics"]
            self.dh = DH(_vec(kin["a"], "kinematics.a"), _vec(kin["d"], "kinematics.d"),
                         _vec(kin["alpha"], "kinematics.alpha"), float(kin["flange_d"]))
            self.q_elbow_flip = float(kin["q_elbow_flip"])
            m = config["margins"]
            self.margins = Margins(float(m["absolute"]), float(m["relative"]), float(m["position"]),
                                   float(m.get("self_collision", 0.0)), float(m.get("scene", 0.0)))
            rt = config["rest_tolerance"]
            self.rest_tolerance = RestTolerance(float(rt["velocity"]), float(rt["acceleration"]))
            self.tools = {name: Tool(name, _vec(t["xyz"], "xyz", 3), _vec(t["rpy"], "rpy", 3), t.get("payload"))
                          for name, t in config["tools"].items()}
            self.links = [_inertial(x) for x in config["links"]]
            self.payloads = {name: [_inertial(x) for x in items] for name, items in config.get("payloads", {}).items()}
            self._collision_config = config.get("collision")
            rect = config.get("rectangular_limits")
            self.rectangular_limits = None if rect is None else {k: _vec(v, f"rectangular_limits.{k}") for k, v in rect.items()}
        except KeyError as exc:
            raise ConfigError(f"{source}: missing key {exc}") from None
        if tool not in self.tools:
            raise ConfigError(f"{source}: unknown tool {tool!r}; known: {sorted(self.tools)}")
        self.tool = self.tools[tool]
        self.ee_frame = tool
        cap = self.joint_limits.velocity_max
        if vb["kind"] == "position_dependent":
            self._velocity_model = VelocityBoundModel(
                "position_dependent", _vec(vb["cap"], "cap"), _vec(vb["offset"], "offset"), _vec(vb["gain"], "gain"),
                _vec(vb["upper_reference"], "upper_reference"), _vec(vb["lower_reference"], "lower_reference"), np.zeros(DOF))
        elif vb["kind"] == "constant":
            z = np.zeros(DOF)
            self._velocity_model = VelocityBoundModel("constant", cap, z, z, z, z, z)
        else:
            raise ConfigError(f"{source}: velocity_bounds.kind must be 'position_dependent' or 'constant'")
        self.safe_joint_limits = self._margined_joint_limits()
        self.safe_cartesian_limits = CartesianLimits(
            **{k: float(self.margins.shrink(getattr(self.cartesian_limits, k))) for k in CartesianLimits.__dataclass_fields__})
        self._safe_velocity_model = replace(
            self._velocity_model, shrink=self.joint_limits.velocity_max - self.safe_joint_limits.velocity_max)
        self._check_limits()

    def _check_limits(self) -> None:
        """Raise :class:`ConfigError` for limits no controller can keep: a rate limit ≤ 0, a
        position range that is empty, margins outside 0 ≤ relative < 1 and ≥ 0 otherwise, or
        safe (margined) limits that come out ≤ 0 or empty (a config once loaded with a
        negative velocity limit, a relative margin of 1.5 or position_min > position_max)."""
        m = self.margins
        for name in ("absolute", "relative", "position", "self_collision", "scene"):
            value = getattr(m, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ConfigError(f"{self.source}: margins.{name} must be a finite number ≥ 0, got {value}")
        if m.relative >= 1.0:
            raise ConfigError(f"{self.source}: margins.relative must be < 1 (a share of each limit), got {m.relative}")
        for label, limits in (("joint_limits", self.joint_limits), ("safe joint limits (after the margins)",
                                                                     self.safe_joint_limits)):
            for name in ("velocity_max", "acceleration_max", "jerk_max", "torque_max", "torque_rate_max"):
                bad = np.flatnonzero(getattr(limits, name) <= 0.0)
                if bad.size:
                    raise ConfigError(f"{self.source}: {label}.{name} must be > 0; joint(s) {(bad + 1).tolist()} "
                                      f"are {getattr(limits, name)[bad].tolist()}")
            bad = np.flatnonzero(limits.position_min >= limits.position_max)
            if bad.size:
                raise ConfigError(f"{self.source}: {label}: position_min must be below position_max; joint(s) "
                                  f"{(bad + 1).tolist()}")
        for label, limits in (("cartesian_limits", self.cartesian_limits), ("safe Cartesian limits (after the margins)",
                                                                          self.safe_cartesian_limits)):
            for name in CartesianLimits.__dataclass_fields__:
                if not getattr(limits, name) > 0.0:
                    raise ConfigError(f"{self.source}: {label}.{name} must be > 0, got {getattr(limits, name)}")

    # ------------------------------------------------------------------ loading
    @classmethod
    def load(cls, name_or_path: str | Path, tool: str = "flange", urdf: str | Path | None = None) -> "Robot":
        """Load ``"fr3"``, ``"panda"`` or a TOML file. ``tool`` picks the end-effector frame
        (``"flange"`` or ``"hand"``; the hand's inertia is added to the dynamics). With ``urdf``
        the kinematic/dynamic model is read from that URDF instead of the DH table."""
        path = Path(name_or_path)
        if path.suffix != ".toml":
            path = CONFIG_DIR / f"{name_or_path}.toml"
            if not path.exists():
                known = sorted(p.stem for p in CONFIG_DIR.glob("*.toml"))
                raise ConfigError(f"unknown robot {name_or_path!r}; known: {known} or a path to a .toml file")
        try:
            config = tomllib.loads(path.read_text())
        except (OSError, tomllib.TOMLDecodeError) as exc:
            raise ConfigError(f"{path}: {exc}") from None
        return cls(config, str(path), tool=tool, urdf=None if urdf is None else str(urdf))

    def _margined_joint_limits(self) -> JointLimits:
        s, m = self.joint_limits, self.margins
        return JointLimits(
            position_min=s.position_min + m.position, position_max=s.position_max - m.position,
            velocity_max=m.shrink(s.velocity_max), acceleration_max=m.shrink(s.acceleration_max),
            jerk_max=m.shrink(s.jerk_max), torque_max=m.shrink(s.torque_max),
            torque_rate_max=m.shrink(s.torque_rate_max))

    # ------------------------------------------------------------------ limits
    @property
    def has_position_dependent_velocity(self) -> bool:
        return self._velocity_model.kind == "position_dependent"

    def velocity_bounds(self, q: Any, safe: bool = False) -> tuple[Any, Any]:
        """(lower, upper) joint velocity bounds (rad/s) at joint position ``q`` (rad).

        FR3: the FCI's position-dependent formulas; Panda: ``±velocity_max``. Works on numpy
        arrays of shape (7,) or (N, 7) and on CasADi 7-vectors (``SX``/``MX``). With
        ``safe=True`` both bounds move towards zero by the config's margins."""
        return (self._safe_velocity_model if safe else self._velocity_model)(q)

    @property
    def velocity_model(self) -> VelocityBoundModel:
        return self._velocity_model

    # ------------------------------------------------------------------ kinematics
    @cached_property
    def kinematics(self) -> "Kinematics":
        from qpik.kinematics import Kinematics

        return Kinematics(self)

    def fk(self, q: np.ndarray, frame: str | None = None) -> np.ndarray:
        """Pose of ``frame`` (default: the end-effector frame) in the base frame, 4×4."""
        return self.kinematics.fk(q, frame or self.ee_frame)

    def jacobian(self, q: np.ndarray, frame: str | None = None) -> np.ndarray:
        """6×7 Jacobian [linear; angular] of ``frame`` origin, expressed in the base frame."""
        return self.kinematics.jacobian(q, frame or self.ee_frame)

    # ------------------------------------------------------------------ collision
    @cached_property
    def collision(self) -> "CapsuleModel":
        """The self-collision capsules of the arm and the tool, with the checked pairs
        (config ``[collision]``, see :mod:`qpik.collision`). ConfigError if the config has none."""
        from qpik.collision import build_capsule_model

        if self._collision_config is None:
            raise ConfigError(f"{self.source}: no [collision] section: this robot has no self-collision model")
        tools = self._collision_config.get("tools", {})
        return build_capsule_model(self._collision_config, tools.get(self.ee_frame), self.source)

    @property
    def has_collision_model(self) -> bool:
        return self._collision_config is not None

    def self_collision_distance(self, q: Any):
        """Smallest distance (m) between the checked capsule pairs at q and the link pair:
        ``q`` (7,) → (float, (link_a, link_b)); (N, 7) → (distances (N,), list of N pairs)."""
        from qpik.collision import self_collision_distance

        return self_collision_distance(self, q)

    def inverse_dynamics(self, q: np.ndarray, dq: np.ndarray, ddq: np.ndarray) -> np.ndarray:
        """Desired joint torque τ_jd = M(q) ddq + C(q, dq) dq (Nm), gravity excluded, as the robot reports it."""
        return self.kinematics.inverse_dynamics(q, dq, ddq)

    def summary(self) -> str:
        s = self.joint_limits
        rows = [f"{self.description} ({self.name}) from {self.source}; end effector: {self.ee_frame}",
                f"{'joint':>6} {'q_min':>8} {'q_max':>8} {'dq_max':>7} {'ddq_max':>8} {'dddq_max':>9} {'tau_max':>8}"]
        for i in range(DOF):
            rows.append(f"{i + 1:>6} {s.position_min[i]:8.4f} {s.position_max[i]:8.4f} {s.velocity_max[i]:7.3f} "
                        f"{s.acceleration_max[i]:8.1f} {s.jerk_max[i]:9.0f} {s.torque_max[i]:8.1f}")
        c = self.cartesian_limits
        rows.append(f"Cartesian: translation {c.translation_velocity_max} m/s, {c.translation_acceleration_max} m/s², "
                    f"{c.translation_jerk_max} m/s³; rotation {c.rotation_velocity_max} rad/s, "
                    f"{c.rotation_acceleration_max} rad/s², {c.rotation_jerk_max} rad/s³")
        rows.append(f"velocity bounds: {self._velocity_model.kind}; q_elbow_flip = {self.q_elbow_flip}")
        return "\n".join(rows)

    def __repr__(self) -> str:
        return f"Robot({self.name!r}, tool={self.ee_frame!r})"


def _vec(value: Any, what: str, n: int = DOF) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.shape != (n,) or not np.all(np.isfinite(arr)):
        raise ConfigError(f"{what}: expected {n} finite numbers, got {value!r}")
    arr.setflags(write=False)
    return arr


def _inertial(x: dict[str, Any]) -> LinkInertial:
    return LinkInertial(x["name"], float(x["mass"]), _vec(x["com"], "com", 3), _vec(x["inertia"], "inertia", 6))


def rpy_matrix(rpy: np.ndarray) -> np.ndarray:
    """Rotation RotZ(yaw) · RotY(pitch) · RotX(roll) (URDF convention)."""
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


def homogeneous(rotation: np.ndarray, translation: np.ndarray) -> np.ndarray:
    out = np.eye(4)
    out[:3, :3] = rotation
    out[:3, 3] = translation
    return out
