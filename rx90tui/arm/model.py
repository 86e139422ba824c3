"""The RX90's kinematic model: forward kinematics, Jacobian and singularity measures.

The chain comes from the URDF (Pinocchio). Joint values at this module's interface are in the
user joint convention (V+ by default, see settings.py); the conversion to the model's angles
(zero = straight up) happens here, once. Cartesian poses are of the tool (the flange plus the
configured tool offset) in the V+ World frame, whose origin is at the shoulder.

An ArmModel holds one Pinocchio `Data` work area: use one ArmModel per thread.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike

from rx90tui.arm.rotations import is_rotation, matrix_to_rpy, matrix_to_zyz, rpy_to_matrix
from rx90tui.arm.settings import N_JOINTS, ArmSettings
from rx90tui.errors import ConfigError

try:  # numpy's singular-value kernel, without np.linalg.svd's checks and conversions
    from numpy.linalg import _umath_linalg

    _svd_values = _umath_linalg.svd
except (ImportError, AttributeError):  # another numpy: the public function
    _svd_values = None

# Translational Jacobian rows are divided by this length before the condition number is taken,
# so that 1 m/s of the tool weighs like 1 rad/s of rotation at arm's length (the upper arm and
# the forearm are both 0.45 m long).
CHARACTERISTIC_LENGTH_M = 0.45

#: The slack, relative to σmax, that :meth:`ArmModel.condition_bound` adds for the rounding
#: of the decompositions it compares (each is backward stable: within a few eps·σmax).
CONDITION_SLACK = 1e-12

FLANGE_FRAME = "flange"
TOOL_FRAME = "tool"
JOINT_NAMES = tuple(f"joint{j}" for j in range(1, N_JOINTS + 1))


@dataclass(frozen=True)
class Pose:
    """Tool (or flange) pose in the V+ World frame (origin at the shoulder).

    position_m: (3,) metres; rotation: (3, 3) rotation matrix, columns = tool axes in World.
    Both are stored as read-only float arrays; construction checks shape, finiteness and that
    the rotation is a proper rotation (ValueError otherwise).
    """

    position_m: np.ndarray
    rotation: np.ndarray

    def __post_init__(self) -> None:
        position = np.array(self.position_m, dtype=float).reshape(-1)
        rotation = np.array(self.rotation, dtype=float)
        # Scalar checks: np.all/np.isfinite on three values cost more than the arithmetic.
        if position.shape != (3,) or not all(map(math.isfinite, position.tolist())):
            raise ValueError(f"position must be 3 finite numbers (m), got {self.position_m!r}")
        if not is_rotation(rotation):
            raise ValueError("rotation must be a finite, orthonormal 3x3 matrix with det +1")
        position.setflags(write=False)
        rotation.setflags(write=False)
        object.__setattr__(self, "position_m", position)
        object.__setattr__(self, "rotation", rotation)

    @classmethod
    def _trusted(cls, position_m: np.ndarray, rotation: np.ndarray) -> Pose:
        """A Pose from arrays the caller guarantees valid: a fresh float (3,) array of finite
        metres and a fresh float (3, 3) proper rotation, owned by no one else (they are made
        read-only, not copied). For the teleoperation hot path, where the values are products
        of already-validated poses; everywhere else use the checking constructor."""
        pose = object.__new__(cls)
        position_m.setflags(write=False)
        rotation.setflags(write=False)
        object.__setattr__(pose, "position_m", position_m)
        object.__setattr__(pose, "rotation", rotation)
        return pose

    @classmethod
    def from_xyz_rpy(
        cls, x: float, y: float, z: float, phi: float, theta: float, psi: float
    ) -> Pose:
        """From x y z (m) and roll pitch yaw (rad), R = Rz(psi)·Ry(theta)·Rx(phi)."""
        angles = (phi, theta, psi)
        if not all(math.isfinite(a) for a in angles):
            raise ValueError(f"roll, pitch, yaw must be finite, got {angles!r}")
        return cls(np.array([x, y, z], dtype=float), rpy_to_matrix(phi, theta, psi))

    def to_xyz_rpy(self) -> tuple[float, ...]:
        """(x, y, z) in m then (phi, theta, psi) roll pitch yaw in rad."""
        return (*(float(v) for v in self.position_m), *matrix_to_rpy(self.rotation))

    def to_xyz_zyz(self) -> tuple[float, ...]:
        """(x, y, z) in m then the V+ (y, p, r) Z-Y-Z Euler angles in rad."""
        return (*(float(v) for v in self.position_m), *matrix_to_zyz(self.rotation))

    def to_se3(self) -> pin.SE3:
        """As a Pinocchio SE3 (World ← tool)."""
        return pin.SE3(np.array(self.rotation), np.array(self.position_m))

    @classmethod
    def from_se3(cls, placement: pin.SE3) -> Pose:
        """From a Pinocchio SE3 (World ← tool)."""
        return cls(placement.translation.copy(), placement.rotation.copy())


def _pose_of(placement: pin.SE3) -> Pose:
    """A frame's placement from this model's forward kinematics at finite joints, as a Pose
    without the constructor's checks (a rotation Pinocchio composed of the chain's is one;
    the checks cost more than the kinematics, which teleoperation runs every sample)."""
    return Pose._trusted(placement.translation.copy(), placement.rotation.copy())


def _as_joint_vector(q: ArrayLike, name: str) -> np.ndarray:
    """Six finite joint values as a float array, or ValueError."""
    # (the common case, six floats already, without asarray's and reshape's calls)
    if type(q) is np.ndarray and q.shape == (N_JOINTS,) and q.dtype == np.float64:
        vector = q
    else:
        vector = np.asarray(q, dtype=float).reshape(-1)
    if vector.shape != (N_JOINTS,) or not all(map(math.isfinite, vector.tolist())):
        raise ValueError(f"{name} must be 6 finite joint values, got {q!r}")
    return vector


class PerThread(threading.local):
    """Work areas, one set per thread, made by ``make()`` (a dict of attributes) on a thread's
    first use. Pinocchio's and Coal's queries write into their work areas, so two threads
    sharing one set would read each other's answers: the control thread measures the nearest
    pair every cycle while the loop plans and checks paths, and the console draws the arm."""

    def __init__(self, make: Callable[[], dict[str, Any]]) -> None:
        self.__dict__.update(make())


class ArmModel:
    """The arm's kinematics: FK, Jacobian, singularity measures, joint ranges.

    Joint values in and out are in rad, user convention; poses are of the tool in World.
    """

    def __init__(self, settings: ArmSettings) -> None:
        self.settings = settings
        path = settings.urdf_path
        try:
            self._pin_model = pin.buildModelFromUrdf(str(path))
        except (RuntimeError, ValueError) as error:
            raise ConfigError("arm.urdf_path", f"cannot load {path} as URDF: {error}") from None
        names = tuple(self._pin_model.names[1:])
        if self._pin_model.nq != N_JOINTS or names != JOINT_NAMES:
            raise ConfigError(
                "arm.urdf_path",
                f"{path}: expected the six revolute joints {JOINT_NAMES}, found {names}",
            )
        if not self._pin_model.existFrame(FLANGE_FRAME):
            raise ConfigError("arm.urdf_path", f"{path}: no link named {FLANGE_FRAME!r}")
        flange_id = self._pin_model.getFrameId(FLANGE_FRAME)
        flange = self._pin_model.frames[flange_id]
        tool_in_flange = pin.SE3(
            rpy_to_matrix(*settings.tool_rpy_rad), np.array(settings.tool_xyz_m)
        )
        self.tool_in_flange = tool_in_flange
        self._tool_id = self._pin_model.addFrame(
            pin.Frame(
                TOOL_FRAME,
                flange.parentJoint,
                flange_id,
                flange.placement * tool_in_flange,
                pin.FrameType.OP_FRAME,
            )
        )
        self._flange_id = flange_id
        pin_model = self._pin_model
        self._work = PerThread(lambda: {"data": pin_model.createData()})
        self._homogenising_divisor = np.ones((N_JOINTS, 1))
        self._homogenising_divisor[:3] = CHARACTERISTIC_LENGTH_M
        # Per joint: the tool point's farthest from it (the r_k of _reach_and_lipschitz, the
        # premise a test checks on the Jacobian) and the bound F_k of condition_bound
        self.tool_reach_m, self.condition_lipschitz = _reach_and_lipschitz(pin_model, self._tool_id)
        # what the anchors of this model's condition bounds carry: one model's singular
        # values say nothing of another's Jacobian
        self._conditioning_token = object()

        self._sign = np.array(settings.joint_sign, dtype=float)
        # The sign of each column and the divisor of each row in one array: dividing by ±d
        # is negating the quotient by d, so one division gives the two operations' values.
        self._signed_divisor = self._homogenising_divisor * self._sign
        self._offset = settings.joint_offset_rad
        self.q_min_rad = settings.q_min_rad
        self.q_max_rad = settings.q_max_rad
        # The same per joint as plain floats, for scalar loops (the closed-form IK).
        self.joint_conventions: tuple[tuple[float, float, float, float], ...] = tuple(
            zip(
                self._sign.tolist(),
                self._offset.tolist(),
                self.q_min_rad.tolist(),
                self.q_max_rad.tolist(),
                strict=True,
            )
        )
        """Per joint: (sign, offset rad, min rad, max rad), user convention."""

        # Link lengths for the closed-form IK, read from the chain rather than repeated here:
        # J2→J3 is the upper arm, J3→J4 the forearm (to the wrist centre), J6→flange the wrist.
        placements = self._pin_model.jointPlacements
        self.upper_arm_m = float(np.linalg.norm(placements[3].translation))
        self.forearm_m = float(np.linalg.norm(placements[4].translation))
        self.wrist_to_flange_m = float(
            np.linalg.norm(placements[5].translation)
            + np.linalg.norm(placements[6].translation)
            + np.linalg.norm(flange.placement.translation)
        )
        # The closed-form IK's constants for this model (rx90tui.arm.ik builds them on its
        # first solve): an attribute, as a weak-keyed dictionary's lookup costs ~1 µs a solve.
        self.ik_geometry: object | None = None

    @property
    def pinocchio_model(self) -> pin.Model:
        """The Pinocchio model (model angles; frames "flange" and "tool")."""
        return self._pin_model

    @property
    def tool_frame_id(self) -> int:
        """Pinocchio frame id of the tool frame."""
        return self._tool_id

    # --- joint convention -------------------------------------------------------------
    def to_model(self, q_user_rad: ArrayLike) -> np.ndarray:
        """User-convention joints (rad) → model angles (rad): sign * q + offset."""
        return self._sign * np.asarray(q_user_rad, dtype=float) + self._offset

    def from_model(self, q_model_rad: ArrayLike) -> np.ndarray:
        """Model angles (rad) → user-convention joints (rad)."""
        return self._sign * (np.asarray(q_model_rad, dtype=float) - self._offset)

    # --- kinematics -------------------------------------------------------------------
    @property
    def _data(self) -> pin.Data:
        return self._work.data

    @property
    def pinocchio_data(self) -> pin.Data:
        """The Pinocchio work area of this model for the calling thread (overwritten by every
        call in that thread)."""
        return self._data

    def tool_placement_model(self, q_model_rad: np.ndarray) -> pin.SE3:
        """Tool pose in World for joints in *model* angles (rad), as a view into the work area:
        valid until the next call on this model; copy it to keep it. The fast path for IK."""
        pin.forwardKinematics(self._pin_model, self._data, q_model_rad)
        return pin.updateFramePlacement(self._pin_model, self._data, self._tool_id)

    def fk(self, q_user_rad: ArrayLike) -> Pose:
        """Tool pose (flange + tool offset) in World for joints in rad, user convention."""
        q_model = self.to_model(_as_joint_vector(q_user_rad, "q_user_rad"))
        return _pose_of(self.tool_placement_model(q_model))

    def flange_pose(self, q_user_rad: ArrayLike) -> Pose:
        """Flange pose in World (no tool offset) for joints in rad, user convention."""
        q_model = self.to_model(_as_joint_vector(q_user_rad, "q_user_rad"))
        pin.forwardKinematics(self._pin_model, self._data, q_model)
        return _pose_of(pin.updateFramePlacement(self._pin_model, self._data, self._flange_id))

    def flange_position(self, q_user_rad: ArrayLike) -> np.ndarray:
        """The flange's position (3,) in World (m), as flange_pose's, without the rotation."""
        q_model = self.to_model(_as_joint_vector(q_user_rad, "q_user_rad"))
        pin.forwardKinematics(self._pin_model, self._data, q_model)
        return pin.updateFramePlacement(
            self._pin_model, self._data, self._flange_id
        ).translation.copy()

    def jacobian(self, q_user_rad: ArrayLike) -> np.ndarray:
        """6×6 geometric Jacobian of the tool, rows (v [m/s], ω [rad/s]) in World axes
        (LOCAL_WORLD_ALIGNED), columns per user-convention joint rate (rad/s)."""
        # dq_model = sign * dq_user
        return self._model_jacobian(q_user_rad) * self._sign

    def _model_jacobian(self, q_user_rad: ArrayLike) -> np.ndarray:
        """The tool's Jacobian per model joint rate (LOCAL_WORLD_ALIGNED), at user joints."""
        q_model = self.to_model(_as_joint_vector(q_user_rad, "q_user_rad"))
        return pin.computeFrameJacobian(
            self._pin_model, self._data, q_model, self._tool_id, pin.LOCAL_WORLD_ALIGNED
        )

    def flange_jacobian_and_position(self, q_user_rad: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """The *flange's* translational Jacobian (3×6, World axes, m/rad per user-convention
        joint) and its position (3,) in World, with one forward kinematics: what moves the
        point the workspace bounds (with a tool, the tool's Jacobian does not: a turn about the
        tool point moves the flange, not the tool)."""
        q_model = self.to_model(_as_joint_vector(q_user_rad, "q_user_rad"))
        jacobian = pin.computeFrameJacobian(
            self._pin_model, self._data, q_model, self._flange_id, pin.LOCAL_WORLD_ALIGNED
        )
        flange = pin.updateFramePlacement(self._pin_model, self._data, self._flange_id)
        return jacobian[:3] * self._sign, flange.translation.copy()

    def _homogenised_jacobian(self, q_user_rad: ArrayLike) -> np.ndarray:
        # One division by (L on the translational rows, 1 on the others) with the columns'
        # signs: the same values as the signed Jacobian divided row by row.
        return self._model_jacobian(q_user_rad) / self._signed_divisor

    def condition_number(self, q_user_rad: ArrayLike) -> float:
        """Condition number (σmax / σmin, ≥ 1, dimensionless) of the Jacobian with its
        translational rows divided by CHARACTERISTIC_LENGTH_M (0.45 m); inf at a singularity."""
        return _condition(self._homogenised_jacobian(q_user_rad))

    def conditioning(self, q_user_rad: ArrayLike) -> Conditioning:
        """The homogenised Jacobian's largest and smallest singular values at ``q_user_rad``
        (:meth:`condition_number` is their ratio), kept with the joints: an anchor for
        :meth:`condition_bound` at joints near it."""
        q = _as_joint_vector(q_user_rad, "q_user_rad")
        sv = _singular_values(self._homogenised_jacobian(q)).tolist()
        return Conditioning(tuple(q.tolist()), sv[0], sv[-1], self._conditioning_token)

    def condition_bound(self, anchor: Conditioning, q_user_rad: ArrayLike) -> float:
        """An upper bound of :meth:`condition_number` at ``q_user_rad`` from the singular values
        at ``anchor``, without a decomposition (inf when the bound says nothing).

        Weyl's inequality: a matrix changed by E has each singular value within ‖E‖₂ of the
        one before. Along the straight joint path from the anchor, the homogenised Jacobian H
        changes by at most ``Σ_k condition_lipschitz[k]·|Δq_k|`` in Frobenius norm (≥ ‖·‖₂):
        see :func:`_reach_and_lipschitz`. So σmax ≤ σmax(anchor) + δ and σmin ≥ σmin(anchor)
        − δ, and the condition number is at most their ratio while σmin(anchor) > δ.
        """
        lipschitz = self.condition_lipschitz
        if lipschitz is None or anchor.model_token is not self._conditioning_token:
            return math.inf  # (an anchor of another model vouches for nothing here)
        q = q_user_rad.tolist() if type(q_user_rad) is np.ndarray else list(q_user_rad)
        # (in floats: six products cost less than numpy's calls on six values)
        delta = sum(f * abs(b - a) for f, a, b in zip(lipschitz, anchor.q_rad, q, strict=True))
        # Weyl's inequality is about exact singular values; the decompositions' own rounding
        # (the anchor's and the one this bound stands for, each within a few eps·σmax) is
        # covered by a slack far above it.
        delta += CONDITION_SLACK * anchor.sigma_max
        # (inf where the exact value may be: a smallest value within 1e-12 of the largest; a
        # NaN joint gives a NaN delta, and no bound)
        return _ratio(anchor.sigma_max + delta, anchor.sigma_min - delta)

    def manipulability(self, q_user_rad: ArrayLike) -> float:
        """Yoshikawa's manipulability sqrt(det(J Jᵀ)) = |det J| of the same homogenised
        Jacobian (dimensionless); 0 at a singularity."""
        return float(abs(np.linalg.det(self._homogenised_jacobian(q_user_rad))))

    # --- joint ranges -----------------------------------------------------------------
    def within_limits(self, q_user_rad: ArrayLike, margin_rad: float = 0.0) -> bool:
        """True if every joint is finite and within [min + margin, max − margin] (rad)."""
        q = np.asarray(q_user_rad, dtype=float).reshape(-1)
        if q.shape != (N_JOINTS,) or not np.all(np.isfinite(q)):
            return False
        return bool(
            np.all(q >= self.q_min_rad + margin_rad) and np.all(q <= self.q_max_rad - margin_rad)
        )

    def limit_violations(self, q_user_rad: ArrayLike) -> list[str]:
        """Human-readable list of the joints outside their range, e.g. 'J3 = 150.0° ∉ [..]'."""
        q = _as_joint_vector(q_user_rad, "q_user_rad")
        out = []
        for j in range(N_JOINTS):
            if not self.q_min_rad[j] <= q[j] <= self.q_max_rad[j]:
                out.append(
                    f"J{j + 1} = {math.degrees(q[j]):.2f}° outside "
                    f"[{self.settings.joint_min_deg[j]:g}°, {self.settings.joint_max_deg[j]:g}°]"
                )
        return out

    def wrap_into_limits(
        self, q_user_rad: ArrayLike, reference_rad: ArrayLike | None = None
    ) -> np.ndarray | None:
        """The joints shifted by whole turns (±2π) into their ranges, each the variant nearest
        `reference_rad` (default: the joint itself); None if some joint has no variant in range."""
        q = _as_joint_vector(q_user_rad, "q_user_rad")
        ref = q if reference_rad is None else _as_joint_vector(reference_rad, "reference_rad")
        out = np.empty(N_JOINTS)
        for j in range(N_JOINTS):
            variants = joint_variants(q[j], self.q_min_rad[j], self.q_max_rad[j])
            if not variants:
                return None
            out[j] = min(variants, key=lambda v, r=ref[j]: abs(v - r))
        return out


@dataclass(frozen=True, slots=True)
class Conditioning:
    """The largest and smallest singular values (dimensionless) of the homogenised Jacobian
    (:meth:`ArmModel.condition_number`'s) at the joints ``q_rad`` (rad, user convention)."""

    q_rad: tuple[float, ...]
    sigma_max: float
    sigma_min: float
    model_token: object = None  # whose (ArmModel.conditioning's; another model: no bound)

    @property
    def condition(self) -> float:
        """σmax / σmin, inf at a singularity (as :meth:`ArmModel.condition_number`)."""
        return _ratio(self.sigma_max, self.sigma_min)


def _reach_and_lipschitz(
    pin_model: pin.Model, tool_id: int
) -> tuple[tuple[float, ...] | None, tuple[float, ...] | None]:
    """Per joint k: ``r_k``, a bound of the tool point's distance (m) from joint k's axis in
    any configuration (the links after it and the tool, end to end), and ``F_k``, a bound of
    ‖∂H/∂q_k‖_F for the homogenised Jacobian H (rows v/L, ω; L = CHARACTERISTIC_LENGTH_M).

    The tool Jacobian's column i is (z_i × (p − o_i), z_i): z_i joint i's axis, o_i its
    origin, p the tool point. Turning joint k turns everything after it about z_k:

    - for i > k, ∂z_i = z_k × z_i (norm ≤ 1) and ∂(p − o_i) = z_k × (p − o_i), so
      ∂(z_i × (p − o_i)) has norm ≤ 2·r_i;
    - for i ≤ k, z_i and o_i stay and ∂p = z_k × (p − o_k): ‖∂(z_i × (p − o_i))‖ ≤ r_k.

    Hence F_k² = Σ_{i>k} (4·r_i²/L² + 1) + (k + 1)·r_k²/L². (None, None) for a chain that
    is not serial and revolute with the tool on its last joint: no bound, every condition
    number exact.
    """
    n = pin_model.njoints - 1
    tool = pin_model.frames[tool_id]
    revolute = all(
        pin_model.joints[j].shortname().startswith("JointModelR") for j in range(1, n + 1)
    )
    if not revolute or tool.parentJoint != n or list(pin_model.parents)[1:] != list(range(n)):
        return None, None
    placements = pin_model.jointPlacements
    lengths = [float(np.linalg.norm(placements[j].translation)) for j in range(1, n + 1)]
    tool_m = float(np.linalg.norm(tool.placement.translation))
    reach = [sum(lengths[k + 1 :]) + tool_m for k in range(n)]
    length2 = CHARACTERISTIC_LENGTH_M**2
    lipschitz = [
        math.sqrt(
            sum(4.0 * reach[i] ** 2 / length2 + 1.0 for i in range(k + 1, n))
            + (k + 1) * reach[k] ** 2 / length2
        )
        for k in range(n)
    ]
    return tuple(reach), tuple(lipschitz)


def _condition(homogenised: np.ndarray) -> float:
    """σmax / σmin of a homogenised Jacobian; inf at a singularity."""
    # Singular values only (no U, V); compared as Python floats, cheaper than numpy scalars.
    sv = _singular_values(homogenised).tolist()
    return _ratio(sv[0], sv[-1])


def _ratio(largest: float, smallest: float) -> float:
    """The condition number of these extreme singular values: inf at a singularity (the
    smallest within 1e-12 of the largest) and for a NaN."""
    return largest / smallest if smallest > largest * 1e-12 else math.inf


def _svd_did_not_converge(err: object, flag: object) -> None:
    raise np.linalg.LinAlgError("SVD did not converge")


def _singular_values(matrix: np.ndarray) -> np.ndarray:
    """np.linalg.svd(matrix, compute_uv=False) of a real matrix, descending: its kernel under
    the same floating-point rules (a failure to converge raises LinAlgError), without the
    wrapper's checks, which cost as much as the decomposition of a 6×6 (every sample)."""
    if _svd_values is None:
        return np.linalg.svd(matrix, compute_uv=False)
    with np.errstate(
        call=_svd_did_not_converge, invalid="call", over="ignore", divide="ignore", under="ignore"
    ):
        return _svd_values(matrix, signature="d->d")


def joint_variants(angle_rad: float, lo_rad: float, hi_rad: float) -> list[float]:
    """All angle + 2πk (k integer) within [lo, hi], ascending. Tiny overshoots (1e-12 rad) of
    a bound, from rounding, are clamped onto it."""
    two_pi = 2.0 * math.pi
    eps = 1e-12
    k = math.ceil((lo_rad - eps - angle_rad) / two_pi)
    out = []
    value = angle_rad + k * two_pi
    while value <= hi_rad + eps:
        out.append(min(max(value, lo_rad), hi_rad))
        value += two_pi
    return out
