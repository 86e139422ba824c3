"""Teleoperation (``rx90Teleop``, SPEC §5, issue 4): tracker samples → safe, smooth arm motion.

One sample at a time: P1 pose of the selected site → site calibration (tracker frame → World,
once, on arrival) → the pose stack → mapping (``ABS_POS`` / ``ABS_ORI``, ``CoefDem``,
:mod:`rx90tui.teleop.mapping`) → jump rejection → the follow step (workspace clamp → IK
nearest the previous joint target → skip if unchanged → singularity scaling → the workspace
path check, on the generator's own preview of the setpoints: the pure
:func:`rx90tui.teleop.follow.follow_step`) → the motion controller's online Ruckig generator
(``MotionController.stream_target``, which clamps for the braking distance within
``joint_margin_deg``). This module keeps the bookkeeping: engagement, holds, status,
counters. The safety rules are in :mod:`rx90tui.teleop.safety`.

Engagement (``BEGIN=1``) is taken on the first applied sample after start, ``Susp`` 1 → 0, a
``SiteM`` change, a (re)connection of the site, a mode change (``ABS_POS``, ``ABS_ORI``,
``CoefDem``, ``Retard``, ``RobotRX90`` 0 → 1), a latched hold being cleared, or a transient
hold (watchdog, jump). It never makes the arm jump:

- engaging from rest (after a stop, ``Susp``, a hold, a site change) first brings the arm to
  rest — a running move order is stopped (the original's change of trajectory type) — and
  pairs the tool's pose at rest with the sample; it is refused at a singular pose (Jacobian
  condition number ≥ ``singular_halt_cond`` or \\|J5\\| < ``wrist_singular_deg``);
- a mode change while following (``ABS_*``, ``CoefDem``, ``Retard``) re-references *on the
  fly*: the pose the arm is heading for is paired with the next applied sample, no stop;
- **Decision**, absolute engagement: an absolute target (``ABS_POS`` or ``ABS_ORI`` = 1)
  farther than ``jump_max_m`` / ``jump_max_deg`` from the tool is refused (transient
  ``jump`` hold, "bring the tracker to the tool"); within that distance the arm approaches it
  through the online generator, within every limit. The same check applies to the first
  target of a relative engagement after the workspace clamp (the arm may rest outside the
  teleoperation workspace after a move order).

Teleoperation owns the pose stack (:attr:`Teleoperation.stack`): every sample goes on it on
arrival (:meth:`Teleoperation.on_sample`). ``Retard`` = 0: the sample is applied at once;
``Retard`` > 0: the control loop (:meth:`Teleoperation.run`) applies, each cycle, the newest
sample whose arrival + ``Retard`` has passed.

``RobotRX90`` = 0: the pipeline computes and the motion controller's commanded joints follow,
but the drive is off (the daemon sets ``motion.drive_enabled``): the measured joints stay still.
"""

from __future__ import annotations

import asyncio
import functools
import logging
import math
import time
from collections import deque
from dataclasses import dataclass, replace

import numpy as np

from rx90tui.arm.collision import CollisionModel, Proximity
from rx90tui.arm.model import ArmModel, Conditioning, Pose
from rx90tui.arm.motion import Mode, MotionController
from rx90tui.arm.robot import JointState
from rx90tui.arm.trajectory import check_joint_margin
from rx90tui.clock import Clock
from rx90tui.core.events import Event, HoldChanged, LogNoted, ParamChanged, SafetyActed
from rx90tui.core.holds import COLLISION, JUMP, SINGULARITY, WATCHDOG, WORKSPACE, Hold
from rx90tui.core.permission import why_not
from rx90tui.core.platforms import age_text
from rx90tui.core.state import DaemonState, TeleopStatus
from rx90tui.protocols.ihm_param import SITE_IHM, SITE_NAMES
from rx90tui.protocols.p1_site import PoseSample
from rx90tui.teleop import safety
from rx90tui.teleop.follow import (
    FollowRules,
    FollowVerdict,
    PathPlanner,
    Step,
    clearance_breached,
    follow_step,
    singular_reason,
)
from rx90tui.teleop.mapping import (
    EngagementReference,
    Mapping,
    calibration_pose,
    hand_in_world,
    target_tool_pose,
)
from rx90tui.teleop.settings import SITE_KEYS, TeleopSettings
from rx90tui.teleop.stack import PoseStack, StampedSample

log = logging.getLogger("rx90tui.teleop")

#: The transient holds this pipeline sets and clears.
OWN_HOLDS = (WATCHDOG, JUMP, SINGULARITY, WORKSPACE, COLLISION)
#: Safety note (an event, no hold) for targets with no joint solution.
REACH = "reach"
#: Safety note (an event, no hold of its own: the workspace hold is on) for targets not
#: streamed because the way there would take the flange out of the workspace.
WORKSPACE_PATH = "workspace_path"
#: How often a follow step decided on a state that a control cycle then changed is decided
#: again before the last try holds the cycles off (a step of about a millisecond meets a
#: 4 ms cycle about one time in four: two tries almost always do).
STALE_RETRIES = 2
#: A follow step that would meet the control thread's next cycle is decided with the cycles
#: held off from the start (the cycle then waits for the step's end, as it waits on the last
#: try above) rather than decided, overtaken and decided again: the step's time is judged as
#: this many times the running mean of the steps' (wall) times...
STEP_BUDGET_FACTOR = 1.5
#: ... that mean's weight for each new step, and its value before the first
STEP_MEAN_WEIGHT = 0.2
STEP_MEAN_START_S = 0.001
#: How many sample → target latencies are kept for the benchmarks.
LATENCY_HISTORY = 100_000
#: Parameters whose change re-references the mapping on the fly (no stop).
_REREFERENCE_PARAMS = {"ABS_POS", "ABS_ORI", "CoefDem", "Retard"}


@dataclass
class TeleopCounters:
    """What the pipeline did with the samples it applied (for the console and the tests)."""

    applied: int = 0  # samples that went through the pipeline (not blocked)
    streamed: int = 0  # new joint targets handed to the trajectory generator
    skipped: int = 0  # joint target unchanged (within skip_tolerance_rad)
    jumps: int = 0  # samples rejected as a jump
    engagements: int = 0
    unreachable: int = 0  # samples whose target had no joint solution
    kept_inside: int = 0  # targets not streamed: the way there would leave the workspace
    redecided: int = 0  # steps decided again: a control cycle ran while they were made
    held_cycles: int = 0  # steps decided with the cycles held off: one was due meanwhile


class Teleoperation:
    """The teleoperation pipeline. Owned by the daemon's event loop; see the module docstring.

    Front ends read :attr:`live_pose` (the newest sample of the selected site, hand in World),
    :attr:`delayed_pose` (the sample last applied, hand in World: the live one ``Retard``
    seconds ago), :attr:`target_pose` (the tool target last streamed, World) and the status
    through ``state.teleop`` (``state.set_teleop``).
    """

    def __init__(
        self,
        *,
        state: DaemonState,
        motion: MotionController,
        model: ArmModel,
        settings: TeleopSettings,
        clock: Clock,
    ) -> None:
        """Raises ValueError when ``joint_margin_deg`` leaves no part of a joint range."""
        self.state = state
        self.motion = motion
        self.model = model
        self.settings = settings
        self.clock = clock
        #: the pose stack (SPEC §5): every sample on arrival, applied after ``Retard``
        self.stack = PoseStack(settings.stack_size)
        self.period_s = float(model.settings.control_period_s)
        # Streamed targets stay this far inside each joint range (the motion controller
        # clamps them with it, for the braking distance).
        self._joint_margin_rad = math.radians(settings.joint_margin_deg)
        check_joint_margin(self._joint_margin_rad, motion.limits)
        self._rules = FollowRules.from_settings(settings, model, motion.limits, motion.collision)
        # What the generator would command towards a joint target, for the path check.
        self._plan: PathPlanner = lambda q: motion.preview_stream(
            q, margin_rad=self._joint_margin_rad
        )
        self.workspace = self._rules.workspace
        self._tracker_in_world = {
            site: calibration_pose(settings.calibration[key]) for site, key in enumerate(SITE_KEYS)
        }

        self.live_pose: Pose | None = None
        self.delayed_pose: Pose | None = None
        self.target_pose: Pose | None = None
        self.engaged = False
        self.counters = TeleopCounters()
        #: the nearest pair at the arm's setpoint when the last target was decided (None:
        #: no collision model, or no target yet)
        self.proximity: Proximity | None = None
        #: seconds from a sample's arrival to its joint target handed to the generator
        self.latency_s: deque[float] = deque(maxlen=LATENCY_HISTORY)

        self._reference: EngagementReference | None = None
        self._mapping: Mapping | None = None
        self._rereference = False
        self._q_target: np.ndarray | None = None  # the joint target last streamed
        self._mapped_previous: Pose | None = None  # the last mapped target (before clamps)
        # The last sample's hand pose (site, its six values, the pose) and the last mapped
        # target (hand, mapping, reference it came from, target): a hand at rest sends the
        # same values again and again, and both are pure functions of them.
        self._last_hand: tuple[int, tuple[float, ...], Pose] | None = None
        self._last_target: tuple[Pose, Mapping, EngagementReference | None, Pose] | None = None
        self._last_arrival: float | None = None  # newest sample of the selected site
        self._connected_since: float | None = None  # samples older than this are stale
        self._active_safety: set[str] = set()
        # condition number of the joint target last streamed (FollowVerdict.cond_next: nan,
        # compute it at the arm; None, at that target)
        self._cond_previous: float | None = math.nan
        # The last exact decomposition of the Jacobian's conditioning: the next step's anchor.
        self._conditioning: Conditioning | None = None
        self._step_mean_s = STEP_MEAN_START_S  # running mean of a follow step's wall time
        self._verdict: tuple[str, str] | None = None  # singularity status, when not "ok"
        self.errors = 0  # unexpected pipeline errors (each held the arm)
        self._workspace_detail = ""
        #: the watchdog's hold for a silent site: (site name, its last sample's time, the
        #: detail said then); the view says the silence's age now from it (issue 18)
        self._silence: tuple[str, float, str] | None = None
        self._refresh_idle_status()
        state.bus.subscribe(self._on_event, {ParamChanged, HoldChanged})

    # -- inputs from the daemon -----------------------------------------------------------
    missed_ticks = 0  # control periods skipped because the loop woke late

    async def run(self) -> None:
        """The teleoperation loop at the control period: delayed samples, watchdog, status.

        Cancellation stops the arm (it decelerates and holds).
        """
        try:
            async for tick in self.clock.ticks(self.period_s):  # missed ticks skipped, counted
                self.missed_ticks += tick.missed
                try:
                    self.tick(tick.now)
                except Exception:  # a bug must not end the watchdog: hold the arm, go on
                    self.fail_safe("teleoperation cycle failed")
        except asyncio.CancelledError:
            if self.engaged:
                self._disengage(stop=True)
            raise

    def fail_safe(self, what: str) -> None:
        """An unexpected error in the pipeline: log it, stop the arm, disengage (re-engages
        on the next good sample)."""
        self.errors += 1
        log.exception("%s; the arm holds", what)
        try:
            self.motion.stop()
            if self.engaged:
                self._disengage(stop=True)
        except Exception:
            log.exception("stopping after a pipeline error failed")

    def tick(self, now: float) -> None:
        """One cycle: apply the due delayed sample (``Retard`` > 0), run the watchdog."""
        retard = float(self.state["Retard"])
        if retard > 0.0:
            due = self.stack.take_due(now, retard)
            if due is not None:
                self._apply(due, now)
        if self.engaged and safety.watchdog_expired(
            self._last_arrival, now, self.settings.watchdog_s
        ):
            last = self._last_arrival if self._last_arrival is not None else now
            detail = self._silence_text(self._site_name(), now - last)
            self._silence = (self._site_name(), last, detail)
            self._disengage_for(WATCHDOG, detail)
        if self.engaged:
            self._refresh_engaged_status()

    def on_sample(self, site: int, sample: PoseSample, now: float) -> None:
        """A sample from master site ``site`` arrived at ``now`` (daemon clock, s).

        Its hand pose in World is computed once, here; the sample goes on the stack and, with
        ``Retard`` = 0, is applied at once.
        """
        tracker = self._tracker_in_world.get(site)
        values = (sample.x, sample.y, sample.z, sample.phi, sample.theta, sample.psi)
        last = self._last_hand
        if tracker is None:
            hand = None
        elif last is not None and last[0] == site and last[1] == values:
            hand = last[2]  # a hand at rest: the same pose as the sample before
        else:
            hand = hand_in_world(sample, tracker)
            self._last_hand = (site, values, hand)
        self.stack.push(now, site, sample, hand)
        if site == self.state["SiteM"]:
            self._last_arrival = now
            self._silence = None
            self.live_pose = hand
        if self.state["Retard"] == 0.0:
            # The newest due sample is this one; older ones still stacked (Retard was just
            # lowered to 0) are dropped, as the control loop would.
            due = self.stack.take_due(now, 0.0)
            if due is not None:
                self._apply(due, now)

    def on_connection(self, site: int, up: bool) -> None:
        """The site (re)connected or dropped: a drop holds the arm; re-engage on a sample."""
        if site != self.state["SiteM"]:
            return
        self._last_arrival = None
        if up:
            self._connected_since = self.clock.now()
            if not self.engaged:
                self._refresh_idle_status()
        else:
            self._connected_since = None
            if self.engaged:
                self._disengage_for(WATCHDOG, f"{self._site_name()} disconnected")
            else:
                self._refresh_idle_status()

    def use_collision(self, collision: CollisionModel | None) -> None:
        """Check streamed targets against ``collision`` from the next sample on (a reloaded
        scene; None: no proximity rule). The arm's nearest pair is measured again then."""
        self._rules = replace(self._rules, collision=collision)
        self.proximity = None

    def on_move_started(self) -> None:
        """A move order started (``SiteM`` = 3): teleoperation is idle."""
        self.engaged = False
        self._reference = None
        self._refresh_idle_status()

    # -- parameters and holds -------------------------------------------------------------
    def _on_event(self, event: Event) -> None:
        payload = event.payload
        if isinstance(payload, HoldChanged):
            if payload.hold_kind != "latched":
                return
            if payload.active:
                self._disengage(stop=True)
            self._refresh_idle_status()
            return
        assert isinstance(payload, ParamChanged)
        name, new = payload.name, payload.new
        if name == "Susp":
            if new == 1:
                self._disengage(stop=True)
            self._refresh_idle_status()
        elif name == "SiteM":
            self._disengage(stop=True)
            self._last_arrival = None
            self._connected_since = None
            if new == SITE_IHM:
                self._clear_own_holds()
            self._refresh_idle_status()
        elif name == "RobotRX90":
            if new == 1:
                # The drive comes back at the measured joints (the motion controller
                # resynchronises): engage again from there, at rest.
                self._disengage(stop=True)
                self._refresh_idle_status()
        elif name in _REREFERENCE_PARAMS and self.engaged:
            self._rereference = True

    # -- the pipeline ---------------------------------------------------------------------
    def _apply(self, stamped: StampedSample, now: float) -> None:
        site = int(self.state["SiteM"])
        if stamped.site != site:
            return
        if self._connected_since is not None and stamped.arrival < self._connected_since:
            return  # from a previous connection
        hand = stamped.hand_in_world
        if hand is None:
            raise ValueError(f"site {stamped.site} is not a master site (0-2)")
        self.delayed_pose = hand
        blocked = self._blocker()
        if blocked is not None:
            self.state.set_teleop(*blocked)
            return
        self.counters.applied += 1
        if not self.engaged:
            with self.motion.cycle_lock:  # rare: engaging decides with no cycle running
                self._try_engage(stamped.pose, hand, now, stamped.arrival)
        elif self._rereference:
            self._rereference = False
            with self.motion.cycle_lock:
                self._engage_on_the_fly(stamped.pose, hand, stamped.arrival)
        else:
            self._follow(stamped.pose, hand, stamped.arrival)

    def _try_engage(self, sample: PoseSample, hand: Pose, now: float, arrival: float) -> None:
        motion = self.motion
        if safety.watchdog_expired(self._last_arrival, now, self.settings.watchdog_s):
            return  # a stale delayed sample: wait for fresh ones
        if motion.mode == Mode.MOVE:
            motion.stop()  # the original's change of trajectory type
        if not self._arm_at_rest():
            self.state.set_teleop("waiting", "bringing the arm to rest before engaging")
            return
        if self.state["RobotRX90"] == 1 and not motion.drive_enabled:
            self.state.set_teleop("waiting", "waiting for the robot link")
            return
        q = motion.commanded.q.copy()
        singular = singular_reason(self.model, q)
        if singular is not None:
            self._safety_hold(SINGULARITY, f"engagement refused: {singular}")
            self.state.set_teleop("holding", f"engagement refused: {singular}")
            return
        tool = self.model.fk(q)
        self._engage(sample, hand, tool, q, arrival, from_rest=True)

    def _engage_on_the_fly(self, sample: PoseSample, hand: Pose, arrival: float) -> None:
        """A mode change while following: the pose the arm heads for is the new reference."""
        assert self._q_target is not None
        tool = self.model.fk(self._q_target)
        self._engage(sample, hand, tool, self._q_target, arrival, from_rest=False)

    def _engage(
        self,
        sample: PoseSample,
        hand: Pose,
        tool: Pose,
        q: np.ndarray,
        arrival: float,
        *,
        from_rest: bool,
    ) -> None:
        mapping = self._current_mapping()
        reference = EngagementReference(hand, tool)
        target = target_tool_pose(
            sample, self._tracker_in_world[int(self.state["SiteM"])], mapping, reference, hand
        )
        verdict = follow_step(
            self._rules, target, q, self.motion.commanded, engaged_from=tool, plan=self._plan
        )
        if verdict.step is Step.TOO_FAR:
            if mapping.abs_pos or mapping.abs_ori:
                why = (
                    f"absolute engagement refused: {verdict.reason}; bring the tracker to the tool"
                )
            else:
                why = (
                    "engagement refused, the tool is outside the teleoperation workspace: "
                    f"{verdict.reason}"
                )
            if not from_rest:
                self._halt_arm()
            self.engaged = False
            self._reference = None
            self._safety_hold(JUMP, why)
            self.state.set_teleop("holding", why)
            return
        self.engaged = True
        self._rereference = False
        self._reference = reference
        self._mapping = mapping
        self._q_target = np.asarray(q, dtype=float).copy()
        self._cond_previous = math.nan
        self._conditioning = None
        self._mapped_previous = target
        self.counters.engagements += 1
        self._clear_own_holds()
        self._verdict = None
        what = "engaged" if from_rest else "re-referenced"
        self.state.bus.publish(LogNoted("info", f"{what}: {self._mode_text(mapping)}"), "teleop")
        self.state.set_teleop("engaged", self._mode_text(mapping))
        self._take(verdict, arrival)

    def _follow(self, sample: PoseSample, hand: Pose, arrival: float) -> None:
        assert self._mapping is not None and self._mapped_previous is not None
        memo = self._last_target
        if (
            memo is not None
            and memo[0] is hand
            and memo[1] is self._mapping
            and memo[2] is self._reference
        ):
            target = memo[3]  # the same hand, mapped the same way (a pure function)
        else:
            target = target_tool_pose(
                sample,
                self._tracker_in_world[int(self.state["SiteM"])],
                self._mapping,
                self._reference,
                hand,
            )
            self._last_target = (hand, self._mapping, self._reference, target)
        previous = self._mapped_previous
        if not self._workspace_detail and (
            target is previous
            or (  # (as lists: np.array_equal's calls cost more than twelve comparisons)
                target.position_m.tolist() == previous.position_m.tolist()
                and target.rotation.tolist() == previous.rotation.tolist()
            )
        ):
            self.counters.skipped += 1  # the hand did not move: nothing to compute
            return
        jump = safety.jump_reason(
            self._mapped_previous, target, self.settings.jump_max_m, self._rules.jump_max_rad
        )
        if jump is not None:
            self._reject_jump(jump)
            return
        self._mapped_previous = target
        assert self._q_target is not None
        # The control cycles run meanwhile (on their own thread): a step decided on a state
        # that a cycle has since changed is decided again, and the last try is made with the
        # cycles held off, so that what is streamed is always what was checked. A step that
        # would meet the next cycle is made with the cycles held off at once: deciding it
        # twice would cost the sample a second step and the cycle's wait all the same.
        motion = self.motion
        if motion.cycle_due_within(STEP_BUDGET_FACTOR * self._step_mean_s):
            self.counters.held_cycles += 1
            with motion.cycle_lock:
                self._decide(target, arrival, None)
            return
        for _ in range(STALE_RETRIES):
            if self._decide(target, arrival, motion.cycles):  # (the basis read first)
                return
        with motion.cycle_lock:
            self._decide(target, arrival, None)

    def _decide(self, target: Pose, arrival: float, basis: int | None) -> bool:
        """One follow step on the commanded state as it is now, taken unless a cycle ran
        since ``basis`` (:meth:`_take`); its time goes into the steps' running mean."""
        # (the computation's own duration, in real seconds on any clock: compared with the
        # time to the control thread's next cycle, which only the real clock has)
        started = time.perf_counter()
        try:
            return self._take(self._follow_step(target, self.motion.commanded), arrival, basis)
        finally:
            spent = time.perf_counter() - started
            self._step_mean_s += STEP_MEAN_WEIGHT * (spent - self._step_mean_s)

    def _follow_step(self, target: Pose, commanded: JointState) -> FollowVerdict:
        """The follow step, every part of it decided on the one ``commanded`` state."""
        assert self._q_target is not None
        margin = self._joint_margin_rad
        return follow_step(
            self._rules,
            target,
            self._q_target,
            commanded,
            self._cond_previous,
            plan=lambda q: self.motion.preview_stream(q, margin_rad=margin, state=commanded),
            anchor=self._conditioning,
        )

    def _take(self, verdict: FollowVerdict, arrival: float, basis: int | None = None) -> bool:
        """Act on a follow step: workspace hold, then the step's holds, status and setpoint.
        False (and nothing done) when a control cycle ran since ``basis``: the step was
        decided on a state that is gone (:meth:`MotionController.stream_target`)."""
        if basis is not None and basis != self.motion.cycles:
            self.counters.redecided += 1
            return False
        if verdict.faces:
            if verdict.step is Step.OUTSIDE:
                self._workspace_detail = (
                    f"the flange is held inside the workspace ({', '.join(verdict.faces)}): "
                    "the way to the new target would cross its edge"
                )
            else:
                self._workspace_detail = (
                    f"the flange is held at the workspace edge ({', '.join(verdict.faces)})"
                )
            self._safety_hold(WORKSPACE, self._workspace_detail)
        else:
            self._workspace_detail = ""
            self._clear_safety(WORKSPACE)
        step = verdict.step
        if step is Step.UNREACHABLE:
            self.counters.unreachable += 1
            if verdict.out_of_range:
                self._verdict = (
                    "joint_bound",
                    "target outside the joint ranges: held at the last one in range",
                )
            else:
                self._verdict = ("holding", "target out of reach: held at the last reachable one")
            self._safety_note(REACH, f"target not followed: {verdict.reason}")
            self.state.set_teleop(*self._verdict)
            return True
        self._clear_note(REACH)
        if step is Step.JOINT_JUMP:
            self._reject_jump(verdict.reason)
        elif step is Step.SKIP:
            self.counters.skipped += 1
        elif step is Step.HALTED:
            self._safety_hold(SINGULARITY, verdict.reason)
            self._verdict = ("halted", "singularity ahead: halted in that direction")
            self.state.set_teleop(*self._verdict)
        elif step is Step.COLLISION:
            # Not streamed: the generator keeps to its previous (checked) target; a step
            # away from the nearest obstacle is always taken and clears the hold.
            self.proximity = verdict.proximity
            self._safety_hold(COLLISION, verdict.reason)
            self._verdict = ("halted", verdict.reason)
            self.state.set_teleop(*self._verdict)
        elif step is Step.OUTSIDE:
            # The generator keeps to its previous (checked) target; the next sample tries
            # again from the arm's state then (the hold's detail disables the skip).
            self.counters.kept_inside += 1
            self._safety_note(WORKSPACE_PATH, f"target not streamed: {verdict.reason}")
            self._refresh_engaged_status()
        elif step is Step.STREAM:
            return self._stream(verdict, arrival, basis)
        return True

    def _stream(self, verdict: FollowVerdict, arrival: float, basis: int | None) -> bool:
        """Hand the step's joint setpoint to the trajectory generator (False: a cycle ran
        since ``basis``, nothing done)."""
        assert verdict.q_send is not None and verdict.singularity is not None
        bound = self.motion.stream_target(
            verdict.q_send, margin_rad=self._joint_margin_rad, basis=basis
        )
        if bound is None:
            return False
        self.latency_s.append(self.clock.now() - arrival)  # the target is the generator's
        self._clear_safety(SINGULARITY)
        self._clear_safety(COLLISION)
        self._clear_note(WORKSPACE_PATH)
        self.proximity = verdict.proximity
        self._cond_previous = verdict.cond_next
        self._conditioning = verdict.conditioning
        self.counters.streamed += 1
        self._q_target = verdict.q_send
        self.target_pose = verdict.target
        if verdict.singularity.status == "slowed":
            self._verdict = ("slowed", "approaching a singularity: motion slowed")
        elif verdict.proximity_scale < 1.0 and verdict.proximity is not None:
            # The pair, not its distance: the status changes when the situation does, not
            # every sample (the distance is on the Arm panel and in the recording).
            self._verdict = (
                "slowed",
                f"near an obstacle ({verdict.proximity.pair}): motion slowed",
            )
        else:
            self._verdict = None
        self._refresh_engaged_status()
        return True

    def _reject_jump(self, reason: str) -> None:
        self.counters.jumps += 1
        self._disengage_for(JUMP, f"sample not followed: {reason}")

    def _disengage_for(self, hold: str, reason: str) -> None:
        """Stop, set a transient hold and report it; the next fresh sample re-engages."""
        self._disengage(stop=True)
        self._safety_hold(hold, reason)
        self.state.set_teleop("holding", reason)

    def _halt_arm(self) -> None:
        """Bring streaming to rest: the quickest stop when every setpoint of it keeps the
        flange inside the workspace, else let the generator finish at its last target (the
        way there passed the same check when it was streamed)."""
        with self.motion.cycle_lock:  # the stop's check and the stop, on one state
            self._halt_arm_now()

    def _halt_arm_now(self) -> None:
        motion = self.motion
        if motion.mode != Mode.STREAM:
            return
        try:
            stop = motion.preview_stop()
        except RuntimeError:  # Ruckig failed on this state: stopping matters more
            log.exception("planning the stop failed; the arm stops the quickest way")
            motion.stop()
            return
        assert stop is not None  # streaming
        start_m = self.model.flange_pose(stop.start_rad).position_m
        if safety.path_faces(self._rules.chain, stop, self.workspace, start_m):
            return
        if clearance_breached(self._rules.collision, stop):
            return  # braking would swerve closer than the stop distance: finish the way there
        motion.stop()

    def _arm_at_rest(self) -> bool:
        """HOLD, or streaming that has reached its target (see :meth:`_halt_arm`)."""
        motion = self.motion
        if motion.mode == Mode.HOLD:
            return True
        c = motion.commanded
        return motion.mode == Mode.STREAM and not c.v.any() and not c.a.any()

    def _disengage(self, *, stop: bool) -> None:
        if stop:
            self._halt_arm()
        self.engaged = False
        self._reference = None
        self._rereference = False
        self._verdict = None
        self._workspace_detail = ""
        self._clear_safety(WORKSPACE)  # re-evaluated at the next engagement

    def _safety_hold(self, name: str, reason: str) -> None:
        if name not in self._active_safety:
            self._active_safety.add(name)
            # the event log says it ("safety NAME: …"), once: not here too
            self.state.bus.publish(SafetyActed(name, reason), "teleop")
        self.state.add_hold(name, "transient", reason, "teleop")

    def _clear_safety(self, name: str) -> None:
        if name in self._active_safety:
            self._active_safety.discard(name)
            self.state.clear_hold(name, "teleop")

    def _safety_note(self, name: str, detail: str) -> None:
        """A safety event once per episode, without a hold (the arm keeps following)."""
        if name not in self._active_safety:
            self._active_safety.add(name)
            self.state.bus.publish(SafetyActed(name, detail), "teleop")

    def _clear_note(self, name: str) -> None:
        self._active_safety.discard(name)

    def _clear_own_holds(self) -> None:
        for name in OWN_HOLDS:
            self._clear_safety(name)

    def _blocker(self) -> tuple[str, str] | None:
        """Why teleoperation cannot move the arm now, as (status, detail), or None (the one
        rule, :func:`rx90tui.core.permission.why_not`)."""
        return why_not(self.state, by="teleop")

    def _refresh_idle_status(self) -> None:
        blocked = self._blocker()
        if blocked is not None:
            self.state.set_teleop(*blocked)
        elif not self.engaged:
            if any(name in self._active_safety for name in (WATCHDOG, JUMP, SINGULARITY)):
                return  # keep the hold's reason on show until re-engagement
            self.state.set_teleop("waiting", f"waiting for samples from {self._site_name()}")

    def _refresh_engaged_status(self) -> None:
        """While engaged: the singularity verdict, else a joint bound, else the workspace."""
        if self._verdict is not None:
            self.state.set_teleop(*self._verdict)
            return
        flags = self.motion.joint_bound
        bound = [f"J{j + 1}" for j, b in enumerate(flags) if b] if any(flags) else None
        if bound:
            self.state.set_teleop(
                "joint_bound", f"{', '.join(bound)} held within the joint-limit margin"
            )
        elif self._workspace_detail:
            self.state.set_teleop("engaged", self._workspace_detail)
        elif self._mapping is not None:
            self.state.set_teleop("engaged", self._mode_text(self._mapping))

    def _current_mapping(self) -> Mapping:
        state = self.state
        return Mapping(
            abs_pos=state["ABS_POS"] == 1,
            abs_ori=state["ABS_ORI"] == 1,
            coef_dem=float(state["CoefDem"]),
            orientation_scale=self.settings.orientation_scale,
        )

    @staticmethod
    @functools.lru_cache(maxsize=64)  # said every streamed sample; a Mapping is frozen
    def _mode_text(mapping: Mapping) -> str:
        pos = "absolute" if mapping.abs_pos else "relative"
        ori = "absolute" if mapping.abs_ori else "relative"
        return f"position {pos}, orientation {ori}, CoefDem {mapping.coef_dem:g}"

    def _silence_text(self, site: str, silent_s: float) -> str:
        return (
            f"no sample from {site} for {age_text(silent_s)} "
            f"(watchdog {self.settings.watchdog_s * 1e3:.0f} ms)"
        )

    def status_at(self, now: float) -> TeleopStatus:
        """The status, a silent site's watchdog hold saying how long it has been silent at
        ``now``: the hold's event (and the log) said it once, at 100 ms; what the front ends
        show follows the real age (issue 18)."""
        status, silence = self.state.teleop, self._silence
        if silence is None or status.detail != silence[2]:
            return status
        silent_s = now - silence[1]
        live = replace(status, detail=self._silence_text(silence[0], silent_s))
        if silent_s >= self.settings.site_timeout_s:  # one long silence, no longer recurring
            live = replace(live, repeats=0, repeat_reason="")
        return live

    def holds_at(self, now: float) -> tuple[Hold, ...]:
        """The active holds, the watchdog's reason as :meth:`status_at` says it."""
        holds, silence = tuple(self.state.holds.active), self._silence
        if silence is None:
            return holds
        live = self._silence_text(silence[0], now - silence[1])
        return tuple(
            replace(h, reason=live) if h.name == WATCHDOG and h.reason == silence[2] else h
            for h in holds
        )

    def _site_name(self) -> str:
        return SITE_NAMES.get(int(self.state["SiteM"]), str(self.state["SiteM"]))


__all__ = ["OWN_HOLDS", "REACH", "WORKSPACE_PATH", "TeleopCounters", "Teleoperation"]
