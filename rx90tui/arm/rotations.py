"""Rotation matrices from and to the two angle sets this project meets. All angles in radians.

- **RPY** (the trackers' `phi theta psi`, SPEC §3 P1): roll about x, then pitch about y, then
  yaw about z, all in the fixed frame: R = Rz(psi) · Ry(theta) · Rx(phi).
  Returned with theta in [−π/2, π/2], phi and psi in (−π, π].
- **axis-angle** (a vector whose direction is the axis and whose norm the angle): Pinocchio's
  ``pin.log3`` / ``pin.exp3``, used to scale a rotation (:func:`scale_rotation`).
- **V+ y/p/r** (the Stäubli controller's `TRANS(x, y, z, y, p, r)`): intrinsic Z-Y-Z Euler
  angles, R = Rz(y) · Ry(p) · Rz(r). Returned with p in [0, π], y and r in (−π, π].

At the gimbal poses (theta = ±π/2, or p = 0 or π) only a combination of the other two angles
is defined; the inverse functions then return phi = 0 (RPY) or y = 0 (Z-Y-Z) and put the whole
rotation in the remaining angle.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike

# Below this, cos(theta) (or sin(p)) counts as exactly zero: the first angle is then arbitrary
# and set to 0. Snapping costs at most ~2·_GIMBAL_EPS rad of rotation, so it must stay well
# under the 1e-12 rad the round trips promise, and above the ~1e-14 noise of an FK product
# (READY reads p ≈ 2e-14 and snaps, as a controller's display would).
_GIMBAL_EPS = 1e-13


def rot_x(angle: float) -> np.ndarray:
    """Rotation about x by `angle` rad."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(angle: float) -> np.ndarray:
    """Rotation about y by `angle` rad."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(angle: float) -> np.ndarray:
    """Rotation about z by `angle` rad."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rpy_to_matrix(phi: float, theta: float, psi: float) -> np.ndarray:
    """R = Rz(psi) · Ry(theta) · Rx(phi) (roll phi, pitch theta, yaw psi; rad)."""
    cf, sf = math.cos(phi), math.sin(phi)
    ct, st = math.cos(theta), math.sin(theta)
    cp, sp = math.cos(psi), math.sin(psi)
    return np.array(
        [
            [cp * ct, cp * st * sf - sp * cf, cp * st * cf + sp * sf],
            [sp * ct, sp * st * sf + cp * cf, sp * st * cf - cp * sf],
            [-st, ct * sf, ct * cf],
        ]
    )


def matrix_to_rpy(R: ArrayLike) -> tuple[float, float, float]:
    """(phi, theta, psi) in rad with R = Rz(psi) · Ry(theta) · Rx(phi); phi = 0 at the gimbal."""
    m = np.asarray(R, dtype=float)
    theta = math.atan2(-m[2, 0], math.hypot(m[0, 0], m[1, 0]))
    phi = 0.0 if math.hypot(m[2, 1], m[2, 2]) < _GIMBAL_EPS else math.atan2(m[2, 1], m[2, 2])
    # psi from M = R · Rx(phi)ᵀ = Rz(psi) · Ry(theta): M[0,1] = −sin psi, M[1,1] = cos psi.
    # These entries stay of order one near the gimbal, so an error in phi there is absorbed
    # into psi instead of being amplified.
    cf, sf = math.cos(phi), math.sin(phi)
    m01 = m[0, 1] * cf - m[0, 2] * sf
    m11 = m[1, 1] * cf - m[1, 2] * sf
    psi = math.atan2(-m01, m11)
    return phi, theta, psi


def zyz_to_matrix(y: float, p: float, r: float) -> np.ndarray:
    """V+ y/p/r (rad): R = Rz(y) · Ry(p) · Rz(r), intrinsic Z-Y-Z."""
    cy, sy = math.cos(y), math.sin(y)
    cp, sp = math.cos(p), math.sin(p)
    cr, sr = math.cos(r), math.sin(r)
    return np.array(
        [
            [cy * cp * cr - sy * sr, -cy * cp * sr - sy * cr, cy * sp],
            [sy * cp * cr + cy * sr, -sy * cp * sr + cy * cr, sy * sp],
            [-sp * cr, sp * sr, cp],
        ]
    )


def matrix_to_zyz(R: ArrayLike) -> tuple[float, float, float]:
    """V+ (y, p, r) in rad with R = Rz(y) · Ry(p) · Rz(r), p in [0, π]; y = 0 at the gimbal."""
    m = np.asarray(R, dtype=float)
    p = math.atan2(math.hypot(m[0, 2], m[1, 2]), m[2, 2])
    y = 0.0 if math.hypot(m[0, 2], m[1, 2]) < _GIMBAL_EPS else math.atan2(m[1, 2], m[0, 2])
    # r from M = Rz(y)ᵀ · R = Ry(p) · Rz(r): M[1,0] = sin r, M[1,1] = cos r (same reason as RPY).
    cy, sy = math.cos(y), math.sin(y)
    m10 = -sy * m[0, 0] + cy * m[1, 0]
    m11 = -sy * m[0, 1] + cy * m[1, 1]
    r = math.atan2(m10, m11)
    return y, p, r


def rotation_angle_between(Ra: ArrayLike, Rb: ArrayLike) -> float:
    """Angle in rad, in [0, π], of the rotation taking Ra to Rb (accurate for small angles)."""
    d = (np.asarray(Ra, dtype=float).T @ np.asarray(Rb, dtype=float)).tolist()
    # atan2 of sin and cos parts: acos((trace − 1)/2) alone loses half the digits near 0.
    sin_part = 0.5 * math.sqrt(
        (d[2][1] - d[1][2]) ** 2 + (d[0][2] - d[2][0]) ** 2 + (d[1][0] - d[0][1]) ** 2
    )
    cos_part = 0.5 * (d[0][0] + d[1][1] + d[2][2] - 1.0)
    return math.atan2(sin_part, cos_part)


def scale_rotation(R: ArrayLike, scale: float) -> np.ndarray:
    """The rotation about the same axis as ``R`` by ``scale`` times its angle (1 = unchanged).

    Through the axis-angle vector, ``exp3(scale · log3(R))`` (Pinocchio's ``log3`` returns
    the angle in [0, π] and keeps the axis of a half turn).
    """
    if scale == 1.0:
        return np.asarray(R, dtype=float)
    return pin.exp3(scale * pin.log3(np.asarray(R, dtype=float)))


def is_rotation(R: ArrayLike, tol: float = 1e-6) -> bool:
    """True if R is a finite 3×3 proper rotation (orthonormal within tol, determinant +1)."""
    m = np.asarray(R, dtype=float)
    if m.shape != (3, 3):
        return False
    (a, b, c), (d, e, f), (g, h, i) = m.tolist()
    # A NaN or an infinity anywhere makes the sum non-finite (huge finite entries too,
    # which are no rotation either).
    if not math.isfinite(a + b + c + d + e + f + g + h + i):
        return False
    # Columns (a, d, g), (b, e, h), (c, f, i): unit length and mutually orthogonal.
    deviations = (
        a * a + d * d + g * g - 1.0,
        b * b + e * e + h * h - 1.0,
        c * c + f * f + i * i - 1.0,
        a * b + d * e + g * h,
        a * c + d * f + g * i,
        b * c + e * f + h * i,
    )
    if max(abs(x) for x in deviations) > tol:
        return False
    return a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g) > 0.0
