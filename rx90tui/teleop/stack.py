"""The pose stack (SPEC §5): a bounded FIFO of time-stamped master-site samples.

Each control cycle applies the newest sample whose arrival time + ``Retard`` has passed; older
ones are dropped from the stack (they were already recorded on arrival), so a tracker faster
than the control loop is never queued up behind it.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

from rx90tui.arm.model import Pose
from rx90tui.protocols.p1_site import PoseSample


@dataclass(frozen=True, slots=True)
class StampedSample:
    """A pose as received: ``arrival`` on the daemon's clock (s), the site number, the pose.

    ``hand_in_world`` is the pose in the robot's World frame (the site's calibration applied,
    once, on arrival; None for a site without a calibration).
    """

    arrival: float
    site: int
    pose: PoseSample
    seq: int
    hand_in_world: Pose | None = None


class PoseStack:
    """Bounded FIFO; when full the oldest sample is dropped (and counted)."""

    def __init__(self, capacity: int = 20_000) -> None:
        self._samples: deque[StampedSample] = deque(maxlen=capacity)
        self.capacity = capacity
        self.received = 0
        self.overflowed = 0
        self.last_arrival: float | None = None
        self.newest: StampedSample | None = None

    def push(
        self, arrival: float, site: int, pose: PoseSample, hand_in_world: Pose | None = None
    ) -> StampedSample:
        """Stack a sample that arrived at ``arrival`` (s, daemon clock) and return it stamped."""
        if len(self._samples) == self.capacity:
            self.overflowed += 1
        self.received += 1
        sample = StampedSample(arrival, site, pose, self.received, hand_in_world)
        self._samples.append(sample)
        self.last_arrival = arrival
        self.newest = sample
        return sample

    def take_due(self, now: float, delay: float) -> StampedSample | None:
        """Pop and return the newest sample with ``arrival + delay <= now`` (None if none)."""
        due: StampedSample | None = None
        samples = self._samples
        while samples and samples[0].arrival + delay <= now:
            due = samples.popleft()
        return due

    def latest(self) -> StampedSample | None:
        """The newest sample received (the operator's live pose), without removing it."""
        return self.newest

    def clear(self) -> None:
        """Forget every pending sample (a site change or reconnection starts afresh)."""
        self._samples.clear()
        self.newest = None

    def __len__(self) -> int:
        return len(self._samples)
