"""Collision geometry of the arm and its cell: distances now, and along a planned path.

The arm's bodies are the ``<collision>`` shapes of the URDF (rx90tui/data/rx90.urdf, which
gives their sizes and sources), plus the tool as a capsule from the flange to the tool point
(``[arm] tool_xyz_m``, radius ``[scene] tool_radius_m``) and the scene's shapes carried by the
tool. The scene's other shapes are fixed in World. Pinocchio places the shapes for a joint
configuration and Coal (the FCL successor, shipped with the ``pin`` wheel) computes the
distance of every checked pair (:data:`NEVER_CHECKED` lists the pairs left out, as MoveIt's
allowed collision matrix does for adjacent links).

A distance is signed: positive is the gap (m) between the two shapes, negative the depth by
which they overlap. Every shape already includes :data:`COLLISION_MARGIN_M` of margin.

Two uses:

- :meth:`CollisionModel.proximity`: the nearest pair for one configuration (each control
  cycle, each teleoperation target);
- :meth:`CollisionModel.check_path`: a planned move (anything with ``at(t) -> (q, v, a)`` and
  a ``duration``) sampled from start to end, densely enough that no configuration between
  two samples can come closer than the stop distance (the bound is proven there).

One ``CollisionModel`` holds one Pinocchio/Coal work area: one per thread.
Joint values rad (user convention), lengths m, times s.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass

import coal
import numpy as np
import pinocchio as pin

from rx90tui.arm.model import ArmModel, PerThread
from rx90tui.arm.rotations import rpy_to_matrix
from rx90tui.arm.settings import ArmSettings
from rx90tui.errors import ConfigError
from rx90tui.scene.settings import SceneSettings, SceneShape

#: The margin (m) included in every link shape of the URDF: a distance of 0 still leaves
#: about this much air between the real parts (the URDF's comment says the same).
COLLISION_MARGIN_M = 0.01

#: The operator's names of the links' bodies.
BODY_NAMES: dict[str, str] = {
    "mounting_face": "base",
    "link1": "shoulder",
    "link2": "upper arm",
    "link3": "elbow",
    "link4": "forearm",
    "link5": "wrist",
    "link6": "flange",
}
TOOL_BODY = "tool"
#: What the tool and the shapes it carries count as (they ride on link6, the flange).
TOOL_LINK = "tool"
#: The fixed base: no joint moves it, so its distance to a fixed obstacle never changes, and
#: the arm stands on the table (their contact is the mounting). It is checked against the
#: moving links only.
BASE_LINK = "mounting_face"

#: Link pairs never checked: neighbours in the chain (they touch by construction); the upper
#: arm and the base, and the forearm and the upper arm (on the real arm the upper arm is
#: mounted beside the shoulder and the forearm folds alongside it: the J2 and J3 ranges are
#: their stops); elbow–wrist and forearm–flange (a distance the chain fixes, or only the
#: wrist's own range limits).
NEVER_CHECKED: frozenset[frozenset[str]] = frozenset(
    frozenset(pair)
    for pair in (
        ("mounting_face", "link1"),
        ("link1", "link2"),
        ("link2", "link3"),
        ("link3", "link4"),
        ("link4", "link5"),
        ("link5", "link6"),
        ("mounting_face", "link2"),
        ("link2", "link4"),
        ("link3", "link5"),
        ("link4", "link6"),
    )
)
#: What the tool and the shapes it carries are never checked against (they are mounted on
#: the flange, at the wrist).
_TOOL_NEIGHBOURS = frozenset({"link5", "link6"})

#: Samples of a path check must be this much (m) beyond the path's floor: the step to the
#: next sample is then never zero (see :meth:`CollisionModel.check_path`).
PATH_TOLERANCE_M = 0.0005
#: Added to pairs_clear's margins: more than Coal's distance tolerance (1e-6 m), so that its
#: "clear" never rests on rounding.
_COAL_SLACK_M = 1e-5
#: A path check gives up (refuses the path) after this many samples: a path that grazes
#: the stop distance along all its length, too close to prove clear in reasonable time.
PATH_MAX_SAMPLES = 20_000


@dataclass(frozen=True)
class Body:
    """One collision shape: its geometry index, operator's name, and what carries it
    (``link`` the URDF link, ``"world"`` for a fixed scene shape)."""

    index: int
    name: str
    link: str
    scene: bool  # from the [scene] table (fixed or attached), not the arm's own


@dataclass(frozen=True)
class Proximity:
    """The nearest checked pair for one configuration: signed ``distance_m`` (negative:
    overlap depth), the two bodies' names, and their nearest points in World (m)."""

    distance_m: float
    body_a: str
    body_b: str
    point_a_m: tuple[float, float, float]
    point_b_m: tuple[float, float, float]

    @property
    def pair(self) -> str:
        return f"{self.body_a} ↔ {self.body_b}"

    def describe(self) -> str:
        """``forearm ↔ table 18.0 mm`` (or ``… overlap 4.0 mm``)."""
        if self.distance_m < 0.0:
            return f"{self.pair} overlap {-self.distance_m * 1e3:.1f} mm"
        return f"{self.pair} {self.distance_m * 1e3:.1f} mm"


#: Nothing to check (no pair): the distance is infinite.
CLEAR = Proximity(math.inf, "", "", (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))


@dataclass(frozen=True)
class PathContact:
    """Where a planned path comes too close: at ``t_s`` (s from its start, ``fraction`` of
    its duration), joints ``q_rad``, the nearest pair there, and the floor it broke (m)."""

    t_s: float
    fraction: float
    q_rad: np.ndarray
    proximity: Proximity
    floor_m: float

    def describe(self) -> str:
        return (
            f"{self.proximity.describe()} at {self.t_s:.3f} s "
            f"({self.fraction * 100:.0f} % of the way; joints "
            f"{', '.join(f'{math.degrees(v):.1f}' for v in self.q_rad)}°), "
            f"closer than {self.floor_m * 1e3:.0f} mm"
        )


#: A planned motion: joints, speeds, accelerations at time t (s from its start).
PlanAt = Callable[[float], tuple[np.ndarray, np.ndarray, np.ndarray]]


def _work_areas(pin_model: pin.Model, geom: pin.GeometryModel, n_bodies: int) -> dict:
    """One thread's work areas for :class:`CollisionModel`'s queries."""
    geom_data = pin.GeometryData(geom)
    for request in geom_data.distanceRequests:
        request.enable_signed_distance = True
    return {
        "data": pin_model.createData(),
        "geom_data": geom_data,
        "margin_data": pin.GeometryData(geom),
        "margins": np.zeros((n_bodies, n_bodies)),
    }


class CollisionModel:
    """The arm's and the scene's shapes, and the distances between them (module docstring)."""

    def __init__(self, model: ArmModel, scene: SceneSettings) -> None:
        self.model = model
        self.scene = scene
        self.slowdown_m = float(scene.proximity_slowdown_m)
        self.stop_m = float(scene.proximity_stop_m)
        pin_model = model.pinocchio_model
        self._pin_model = pin_model
        path = str(model.settings.urdf_path)
        try:
            geom = pin.buildGeomFromUrdf(pin_model, path, pin.GeometryType.COLLISION)
        except (RuntimeError, ValueError) as error:
            raise ConfigError(
                "arm.urdf_path", f"cannot read {path}'s collision shapes: {error}"
            ) from None
        bodies: list[Body] = []
        for i, obj in enumerate(geom.geometryObjects):
            link = pin_model.frames[obj.parentFrame].name
            bodies.append(Body(i, BODY_NAMES.get(link, link), link, scene=False))
        tool_frame = pin_model.frames[model.tool_frame_id]
        flange_frame = pin_model.frames[pin_model.getFrameId("flange")]
        joint6 = tool_frame.parentJoint
        tool_in_joint6 = tool_frame.placement
        tool_vector = np.asarray(model.tool_in_flange.translation, dtype=float)
        tool_length = float(np.linalg.norm(tool_vector))
        if tool_length > 1e-6 and scene.tool_radius_m > 0.0:
            # A capsule along the segment flange → tool point, in the flange frame.
            axis = tool_vector / tool_length
            placement = flange_frame.placement * pin.SE3(_rotation_z_to(axis), tool_vector / 2.0)
            obj = pin.GeometryObject(
                TOOL_BODY,
                joint6,
                tool_frame.parentFrame,
                placement,
                coal.Capsule(scene.tool_radius_m, tool_length),
            )
            bodies.append(Body(geom.addGeometryObject(obj), TOOL_BODY, TOOL_LINK, scene=False))
        for shape in scene.shapes:
            local = pin.SE3(rpy_to_matrix(*shape.rpy_rad), np.array(shape.center_m, dtype=float))
            if shape.attached == "tool":
                joint, frame, link = joint6, model.tool_frame_id, TOOL_LINK
                placement = tool_in_joint6 * local
            else:
                joint, frame, placement, link = 0, 0, local, "world"
            obj = pin.GeometryObject(
                f"scene:{shape.name}", joint, frame, placement, _coal_shape(shape)
            )
            bodies.append(Body(geom.addGeometryObject(obj), shape.name, link, scene=True))
        self.bodies = tuple(bodies)
        for a, b in _checked_pairs(self.bodies):
            geom.addCollisionPair(pin.CollisionPair(a.index, b.index))
        self.geometry_model = geom
        n_bodies = len(bodies)
        self._work = PerThread(lambda: _work_areas(pin_model, geom, n_bodies))
        self._pairs = tuple(
            (self.bodies[p.first], self.bodies[p.second]) for p in geom.collisionPairs
        )
        self._reach_m = _reach_per_joint(pin_model, geom)
        self._reach_list: list[float] = self._reach_m.tolist()
        # The last two queries (model joints as bytes) and their answers, the most recent
        # first: the shapes never change, so the same joints give the same nearest pair. Two,
        # so that the control cycle's answer survives the samples between two cycles (each
        # asks for it, then for its own target).
        self._recent: tuple[tuple[bytes, Proximity], ...] = ((b"", CLEAR), (b"", CLEAR))
        # Per checked pair, Σ of its two bodies' reach per joint (a fixed body's is 0): the
        # pair's own sweep bound (see pairs_clear).
        per_body = [_reach_of(pin_model, obj) for obj in geom.geometryObjects]
        self._pair_reach_m = np.array(
            [per_body[a.index] + per_body[b.index] for a, b in self._pairs]
        ).reshape(len(self._pairs), len(self._reach_m))
        self._pair_first = np.array([p.first for p in geom.collisionPairs], dtype=int)
        self._pair_second = np.array([p.second for p in geom.collisionPairs], dtype=int)
        self._vmax = np.asarray(model.settings.vmax_rad_s, dtype=float)
        self._amax = np.asarray(model.settings.amax_rad_s2, dtype=float)
        # Σ R_j·vmax_j: the fastest any point of any body can move (m/s), see check_path.
        self._speed_bound_m_s = float(self._reach_m @ self._vmax)

    # Pinocchio's and Coal's work areas, the calling thread's own (PerThread).
    @property
    def _data(self) -> pin.Data:
        return self._work.data

    @property
    def _geom_data(self) -> pin.GeometryData:
        return self._work.geom_data

    @property
    def _margin_data(self) -> pin.GeometryData:
        """pairs_clear's own work area: Coal's collision test with a security margin per pair
        (reading every pair's distance back through the binding costs ~2.5 µs a pair)."""
        return self._work.margin_data

    @property
    def _margins(self) -> np.ndarray:
        return self._work.margins

    # --- one configuration ---------------------------------------------------------------
    @property
    def pair_count(self) -> int:
        """How many pairs each query checks."""
        return len(self._pairs)

    @property
    def pairs(self) -> tuple[tuple[Body, Body], ...]:
        return self._pairs

    def proximity(self, q_user_rad: np.ndarray) -> Proximity:
        """The nearest checked pair at joints ``q_user_rad`` (rad, user convention)."""
        if not self._pairs:
            return CLEAR
        q_model = self.model.to_model(q_user_rad)
        key = q_model.tobytes()
        # Never changed in place, only replaced: two threads ask (the control cycle and the
        # loop), and each reads one consistent pair of answers.
        first, second = self._recent
        if key == first[0]:
            return first[1]
        if key == second[0]:  # the control cycle's query, asked again by teleoperation
            self._recent = (second, first)
            return second[1]
        index = pin.computeDistances(
            self._pin_model, self._data, self.geometry_model, self._geom_data, q_model
        )
        result = self._geom_data.distanceResults[index]
        a, b = self._pairs[index]
        pa = result.getNearestPoint1()
        pb = result.getNearestPoint2()
        found = Proximity(
            float(result.min_distance),
            a.name,
            b.name,
            (float(pa[0]), float(pa[1]), float(pa[2])),
            (float(pb[0]), float(pb[1]), float(pb[2])),
        )
        self._recent = ((key, found), first)
        return found

    def distances(self, q_user_rad: np.ndarray) -> list[tuple[Body, Body, float]]:
        """Every checked pair's signed distance (m) at these joints (for tests and tools)."""
        distances = self.pair_distances(q_user_rad)
        return [(a, b, float(d)) for (a, b), d in zip(self._pairs, distances, strict=True)]

    def contacts(self, q_user_rad: np.ndarray) -> list[tuple[Body, Body]]:
        """The pairs Coal's collision test (not the distance) finds in contact."""
        q_model = self.model.to_model(q_user_rad)
        pin.computeCollisions(
            self._pin_model, self._data, self.geometry_model, self._geom_data, q_model, False
        )
        return [
            pair
            for pair, r in zip(self._pairs, self._geom_data.collisionResults, strict=True)
            if r.isCollision()
        ]

    def placements(self, q_user_rad: np.ndarray) -> list[tuple[Body, pin.SE3]]:
        """Every body's placement in World at these joints (for the pictures)."""
        q_model = self.model.to_model(q_user_rad)
        pin.updateGeometryPlacements(
            self._pin_model, self._data, self.geometry_model, self._geom_data, q_model
        )
        return [(b, pin.SE3(self._geom_data.oMg[b.index])) for b in self.bodies]

    def speed_scale(self, distance_m: float) -> float:
        """MoveIt Servo's proximity scale: 1 at or beyond the slowdown distance, falling
        linearly to 0 at the stop distance (and 0 below it)."""
        if distance_m >= self.slowdown_m:
            return 1.0
        if distance_m <= self.stop_m:
            return 0.0
        return (distance_m - self.stop_m) / (self.slowdown_m - self.stop_m)

    # --- a planned path ------------------------------------------------------------------
    def displacement_bound_m(self, v_rad_s: np.ndarray, dt_s: float) -> float:
        """How far (m) any point of any body can move within ``dt_s`` of a state with joint
        speeds ``v_rad_s``, given the arm's speed and acceleration limits."""
        v = np.abs(np.asarray(v_rad_s, dtype=float))
        per_joint = np.minimum(self._vmax * dt_s, v * dt_s + 0.5 * self._amax * dt_s * dt_s)
        return float(self._reach_m @ per_joint)

    def sweep_bound_m(self, extent_rad: np.ndarray) -> float:
        """How far (m) any point of any body can be from where it starts, along any motion
        whose joints stay within ``extent_rad`` of their start (per joint, rad): Σ_j R_j·e_j
        (the straight joint-space segment to any configuration reached moves each point at
        most that far, and the point's place depends on the configuration only)."""
        # In floats: six products cost less than numpy's calls on six values.
        extent = np.asarray(extent_rad, dtype=float).tolist()
        return sum(r * abs(e) for r, e in zip(self._reach_list, extent, strict=True))

    def pairs_clear(self, q_user_rad: np.ndarray, extent_rad: np.ndarray, floor_m: float) -> bool:
        """True when no checked pair can come closer than ``floor_m`` along any motion whose
        joints stay within ``extent_rad`` of ``q_user_rad`` (per joint, rad): pair by pair,
        its distance at the start less the two bodies' own sweep bounds.

        The bound of :meth:`sweep_bound_m` taken per body: a point of body a is at most
        R_j(a) from joint j's axis (R_j(a) = 0 for the joints that do not move it), so it
        moves at most Σ_j R_j(a)·e_j, and the pair's distance shrinks by at most that plus
        the same for b. Tighter than the whole arm's bound where it matters: the shoulder
        next to the table moves little whatever J1 does, the wrist far from it moves much.
        One distance query (every pair's) and one small product."""
        if not self._pairs:
            return True
        bounds = self._pair_reach_m @ np.abs(np.asarray(extent_rad, dtype=float))
        # Coal's collision test with a security margin m says whether the distance is below
        # m: with m = floor + the pair's bound (and Coal's tolerance), "no collision" is the
        # inequality above for every pair, in one call.
        margins = bounds + (floor_m + _COAL_SLACK_M)
        if margins.min() <= 0.0:  # only an arm already overlapping: read the distances
            distances = self.pair_distances(q_user_rad)
            return bool(np.min(distances - bounds) >= floor_m)
        matrix = self._margins
        matrix[self._pair_first, self._pair_second] = margins
        matrix[self._pair_second, self._pair_first] = margins
        self._margin_data.setSecurityMargins(self.geometry_model, matrix, True, True)
        return not pin.computeCollisions(
            self._pin_model,
            self._data,
            self.geometry_model,
            self._margin_data,
            self.model.to_model(q_user_rad),
            True,
        )

    def pair_distances(self, q_user_rad: np.ndarray) -> np.ndarray:
        """Every checked pair's signed distance (m) at these joints, in :attr:`pairs` order."""
        if self._pairs:
            pin.computeDistances(
                self._pin_model,
                self._data,
                self.geometry_model,
                self._geom_data,
                self.model.to_model(q_user_rad),
            )
        return np.array([r.min_distance for r in self._geom_data.distanceResults])

    def _step_for(self, v_rad_s: np.ndarray, budget_m: float) -> float:
        """The longest dt (s) whose displacement bound from this state is ≤ ``budget_m``."""
        # Two valid bounds (each sums an upper bound per joint): the speed limit alone, and
        # the current speed plus the acceleration limit. Either one's dt is safe.
        dt_vmax = budget_m / self._speed_bound_m_s
        b = float(self._reach_m @ np.abs(np.asarray(v_rad_s, dtype=float)))
        a = 0.5 * float(self._reach_m @ self._amax)
        dt_acc = (2.0 * budget_m) / (b + math.sqrt(b * b + 4.0 * a * budget_m))
        return max(dt_vmax, dt_acc)

    def check_path(
        self,
        at: PlanAt,
        duration_s: float,
        *,
        floor_m: float | None = None,
        capped: bool = True,
        start: Proximity | None = None,
    ) -> tuple[PathContact | None, int]:
        """Check a planned motion from t = 0 to ``duration_s``: the first place it comes
        closer than ``floor_m`` (default: the stop distance), or None; and the number of
        configurations checked. ``capped``: no body moves more than half the stop distance
        between two samples (False: only the bound's own step, for teleoperation's many short
        checks); ``start`` is the nearest pair at t = 0 when the
        caller already knows it.

        The bound. Let R_j be the farthest any point of a body that joint j moves can be from
        j's axis (:func:`_reach_per_joint`, a sum of link lengths and shape extents that holds
        in every configuration). A point p moves with speed |ṗ| ≤ Σ_j R_j·|q̇_j|, and within
        dt of a sample where the joint speeds are v, |q̇_j| ≤ min(vmax_j, |v_j| + amax_j·t), so
        p moves at most D(dt) = Σ_j R_j·min(vmax_j·dt, |v_j|·dt + amax_j·dt²/2)
        (:meth:`displacement_bound_m`). The distance between two bodies changes by at most
        the sum of their displacements, 2·D. At a sample with distance d ≥ floor +
        PATH_TOLERANCE_M, the next sample is taken where D = min(stop/2, (d − floor)/2): no
        body moves more than half the stop distance between samples (``capped``), and every
        configuration between the two is at least d − 2·D ≥ floor away. By induction the
        whole path — every setpoint the controller will command on it — keeps the floor.
        The steps never shrink below the time to move PATH_TOLERANCE_M / 2, so the check ends.
        """
        floor = self.stop_m if floor_m is None else float(floor_m)
        duration = max(0.0, float(duration_s))
        t = 0.0
        samples = 0
        while True:
            q, v, _ = at(t)
            q = np.asarray(q, dtype=float)
            prox = start if (start is not None and t == 0.0) else self.proximity(q)
            samples += 1
            if prox.distance_m < floor + PATH_TOLERANCE_M or samples > PATH_MAX_SAMPLES:
                fraction = t / duration if duration > 0.0 else 1.0
                return PathContact(t, fraction, q.copy(), prox, floor), samples
            if t >= duration:
                return None, samples
            budget = (prox.distance_m - floor) / 2.0
            if capped:
                budget = min(budget, self.stop_m / 2.0)
            t = min(duration, t + self._step_for(np.asarray(v, dtype=float), budget))


def _rotation_z_to(axis: np.ndarray) -> np.ndarray:
    """A rotation taking +z onto the unit vector ``axis``."""
    z = np.array([0.0, 0.0, 1.0])
    cross = np.cross(z, axis)
    s = float(np.linalg.norm(cross))
    c = float(z @ axis)
    if s < 1e-12:
        return np.eye(3) if c > 0.0 else np.diag([1.0, -1.0, -1.0])
    k = cross / s
    kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + s * kx + (1.0 - c) * (kx @ kx)


def _coal_shape(shape: SceneShape) -> coal.CollisionGeometry:
    if shape.kind == "box":
        return coal.Box(*shape.size_m)
    if shape.kind == "cylinder":
        return coal.Cylinder(shape.radius_m, shape.length_m)
    return coal.Halfspace(np.array([0.0, 0.0, 1.0]), 0.0)


def _checked_pairs(bodies: Iterable[Body]) -> list[tuple[Body, Body]]:
    """The pairs to check: arm ↔ arm (less :data:`NEVER_CHECKED` and the tool's neighbours),
    moving arm ↔ fixed scene, carried shapes ↔ fixed scene and arm. Two fixed bodies (the
    base and a fixed shape, two fixed shapes) are never checked: nothing moves them."""
    bodies = list(bodies)
    out = []
    for i, a in enumerate(bodies):
        for b in bodies[i + 1 :]:
            fixed_a = a.link in ("world", BASE_LINK)
            fixed_b = b.link in ("world", BASE_LINK)
            if fixed_a and fixed_b:
                continue
            if a.link == b.link:
                continue  # one rigid body (a link's shapes, the tool and what it carries)
            if frozenset((a.link, b.link)) in NEVER_CHECKED:
                continue
            if TOOL_LINK in (a.link, b.link) and ({a.link, b.link} & _TOOL_NEIGHBOURS):
                continue
            out.append((a, b))
    return out


def _bounding_radius(geometry: coal.CollisionGeometry) -> float:
    """The radius (m) of a sphere about the shape's origin containing it."""
    if isinstance(geometry, coal.Sphere):
        return float(geometry.radius)
    if isinstance(geometry, coal.Capsule):
        return float(geometry.radius + geometry.halfLength)
    if isinstance(geometry, coal.Cylinder):
        return float(math.hypot(geometry.radius, geometry.halfLength))
    if isinstance(geometry, coal.Box):
        return float(np.linalg.norm(geometry.halfSide))
    raise TypeError(f"no bounding radius for a {type(geometry).__name__}")


def _reach_per_joint(pin_model: pin.Model, geom: pin.GeometryModel) -> np.ndarray:
    """Per joint j (1..6), R_j: an upper bound on the distance from joint j's axis to any
    point of a shape that joint j moves, in every configuration (m): the lengths of the
    chain from j to the shape's joint, plus the shape's offset and bounding radius (the
    triangle inequality; the distance to the axis is at most that to the joint's origin)."""
    n = pin_model.njoints - 1
    link_m = [float(np.linalg.norm(pin_model.jointPlacements[k].translation)) for k in range(n + 1)]
    reach = np.zeros(n)
    for obj in geom.geometryObjects:
        k = obj.parentJoint
        if k == 0:
            continue
        extent = float(np.linalg.norm(obj.placement.translation)) + _bounding_radius(obj.geometry)
        for j in range(1, k + 1):
            reach[j - 1] = max(reach[j - 1], sum(link_m[j + 1 : k + 1]) + extent)
    return reach


def _reach_of(pin_model: pin.Model, obj: pin.GeometryObject) -> np.ndarray:
    """Per joint j (1..6), the farthest a point of this one shape can be from joint j's
    axis, in every configuration (m; 0 for the joints that do not move it): as
    :func:`_reach_per_joint`, for one shape."""
    n = pin_model.njoints - 1
    reach = np.zeros(n)
    k = obj.parentJoint
    if k == 0:
        return reach
    link_m = [float(np.linalg.norm(pin_model.jointPlacements[i].translation)) for i in range(n + 1)]
    extent = float(np.linalg.norm(obj.placement.translation)) + _bounding_radius(obj.geometry)
    for j in range(1, k + 1):
        reach[j - 1] = sum(link_m[j + 1 : k + 1]) + extent
    return reach


def ready_pose_rad(settings: ArmSettings) -> np.ndarray:
    """READY (the arm straight up, model zero) in the user convention (rad)."""
    sign = np.array(settings.joint_sign, dtype=float)
    return sign * (np.zeros(len(sign)) - settings.joint_offset_rad)


def refuse_overlap(
    collision: CollisionModel,
    scene: SceneSettings,
    q_rad: np.ndarray,
    where: str,
    source: str | None = None,
) -> None:
    """ConfigError naming the shape's key when a scene shape (or one the tool carries)
    overlaps the arm at joints ``q_rad``; ``where`` says which pose that is."""
    keys = {s.name: s.key for s in scene.shapes}
    for a, b, distance in collision.distances(q_rad):
        if distance > 0.0 or not (a.scene or b.scene):
            continue
        shape, other = (a, b) if a.scene else (b, a)
        raise ConfigError(
            keys.get(shape.name, "scene"),
            f"{shape.name!r} overlaps the arm's {other.name} {where} "
            f"(by {-distance * 1e3:.1f} mm): move it or make it smaller",
            source,
        )


def validate_scene(model: ArmModel, scene: SceneSettings, source: str | None = None) -> None:
    """ConfigError naming the shape's key when a scene shape overlaps the arm at READY
    (or when a shape carried by the tool overlaps the arm there)."""
    collision = CollisionModel(model, scene)
    refuse_overlap(collision, scene, ready_pose_rad(model.settings), "at READY", source)
