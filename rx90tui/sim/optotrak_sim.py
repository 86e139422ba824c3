"""A simulated Optotrak for ``rx90tui optotrak --simulate``: a rigid body moving like the
simulated hand (:class:`~rx90tui.sim.site_sim.HandMotion`), its markers seen with noise and
hidden at random, as the camera would report them (mm, a hidden marker as NDI's −3.697e28).

Occlusion is a two-state chain per marker and frame (seen → hidden with ``p_hide``, hidden →
seen with ``p_show``), so markers vanish for a few frames at a time as a hand turns the body,
and now and then too many are hidden for a fit: the driver then says the body is lost.
"""

from __future__ import annotations

from collections.abc import AsyncIterator
from dataclasses import dataclass

import numpy as np

from rx90tui.arm.rotations import rpy_to_matrix
from rx90tui.clock import Clock, MonotonicClock
from rx90tui.drivers.optotrak import BodyLayout, MarkerFrame, MarkerLineError
from rx90tui.sim.site_sim import HandMotion

#: What NDI's API reports for a marker it cannot see (mm).
NDI_MISSING_MM = -3.697314e28

#: Where the body moves: 1.5 m in front of the camera, along the camera's −z (m).
BODY_CENTRE_M = (0.0, 0.0, -1.5)


@dataclass
class SimulatedOptotrak:
    """Frames of ``layout`` moving as ``motion``; Gaussian noise of ``noise_mm`` per
    coordinate; occlusion chain ``p_hide`` / ``p_show`` per frame; ``seed`` for repeatability."""

    layout: BodyLayout
    motion: HandMotion
    noise_mm: float = 0.1
    p_hide: float = 0.02
    p_show: float = 0.15
    seed: int | None = None

    def __post_init__(self) -> None:
        self.rng = np.random.default_rng(self.seed)
        self.hidden = np.zeros(self.layout.count, dtype=bool)
        self.model_mm = np.asarray(self.layout.markers_mm, dtype=float)

    def frame(self, t: float) -> MarkerFrame:
        """The frame at body time ``t`` (s), advancing the occlusion chain by one frame."""
        pose = self.motion.at(t)
        rotation = rpy_to_matrix(pose.phi, pose.theta, pose.psi)
        origin_mm = 1000.0 * np.array([pose.x, pose.y, pose.z])
        markers = self.model_mm @ rotation.T + origin_mm
        markers += self.rng.normal(0.0, self.noise_mm, markers.shape)
        flip = self.rng.random(self.layout.count)
        self.hidden = np.where(self.hidden, flip >= self.p_show, flip < self.p_hide)
        markers[self.hidden] = NDI_MISSING_MM
        return MarkerFrame(t, markers)


class SimulatedSource:
    """A :class:`~rx90tui.drivers.optotrak.MarkerSource`: the simulator at ``rate_hz``."""

    def __init__(self, sim: SimulatedOptotrak, rate_hz: float, clock: Clock | None = None) -> None:
        self.sim = sim
        self.rate_hz = rate_hz
        self.clock = clock if clock is not None else MonotonicClock()
        #: frame periods skipped because the loop woke a whole period late or more
        self.missed_ticks = 0

    async def frames(self) -> AsyncIterator[MarkerFrame | MarkerLineError]:
        t0 = self.clock.now()
        async for tick in self.clock.ticks(1.0 / self.rate_hz):
            self.missed_ticks += tick.missed  # suspended: skip ahead instead of bursting
            yield self.sim.frame(tick.now - t0)


def default_simulator(layout: BodyLayout, seed: int | None = None) -> SimulatedOptotrak:
    """The ``--simulate`` body: the demo hand's motion around :data:`BODY_CENTRE_M`."""
    return SimulatedOptotrak(layout, HandMotion(centre_m=BODY_CENTRE_M), seed=seed)


__all__ = ["BODY_CENTRE_M", "NDI_MISSING_MM", "SimulatedOptotrak", "SimulatedSource"]
