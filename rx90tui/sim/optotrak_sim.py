"""A simulated Optotrak for ``rx90tui optotrak --simulate``: a rigid body moving like the
simulated hand (:class:`~rx90tui.sim.site_sim.HandMotion`), its markers seen with noise and
hidden at random, as the camera would report them (mm, a hidden marker as NDI's −3.697e28).

Occlusion is a two-state chain per marker and frame (seen → hidden with ``p_hide``, hidden →
seen with ``p_show``), so markers vanish for a few frames at a time as a hand turns the body,
and now and then too many are hidden for a fit: the driver then says the body is lost.

:func:`write_sample` made the marker file shipped with the package
(:data:`~rx90tui.drivers.optotrak.SAMPLE_MARKERS`): ``python -m rx90tui.sim.optotrak_sim FILE``
makes it again.
"""

from __future__ import annotations

import sys
from collections.abc import AsyncIterator, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rx90tui.arm.rotations import rpy_to_matrix
from rx90tui.clock import Clock, MonotonicClock
from rx90tui.drivers.optotrak import (
    BodyLayout,
    MarkerFrame,
    MarkerLineError,
    format_marker_line,
)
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


#: The shipped sample: 4 s at 100 Hz, the body covered (every marker hidden) in this stretch (s).
SAMPLE_SECONDS, SAMPLE_RATE_HZ, SAMPLE_COVERED_S, SAMPLE_SEED = 4.0, 100.0, (2.0, 2.5), 18


def sample_frames(
    layout: BodyLayout | None = None,
    seconds: float = SAMPLE_SECONDS,
    rate_hz: float = SAMPLE_RATE_HZ,
    covered_s: tuple[float, float] = SAMPLE_COVERED_S,
    seed: int = SAMPLE_SEED,
) -> Iterator[MarkerFrame]:
    """The ``--simulate`` body's frames at fixed times, as a hand would show it: markers
    hidden now and then, and every one hidden while ``covered_s`` lasts (a hand over the
    body). Coordinates to the µm, as a camera of 0.1 mm noise is worth."""
    sim = default_simulator(layout or BodyLayout(), seed)
    for n in range(round(seconds * rate_hz)):
        t = round(n / rate_hz, 6)
        markers = sim.frame(t).markers_mm
        if covered_s[0] <= t < covered_s[1]:
            markers[:] = NDI_MISSING_MM
        seen = markers > -1e28
        markers[seen] = markers[seen].round(3)
        yield MarkerFrame(t, markers)


def write_sample(path: str | Path) -> int:
    """Write the sample marker file (see :func:`sample_frames`); returns the frames written."""
    frames = list(sample_frames())
    start, end = SAMPLE_COVERED_S
    header = (
        "rx90tui's sample Optotrak marker file: rx90tui optotrak --replay FILE\n"
        "Made by rx90tui's own simulator (python -m rx90tui.sim.optotrak_sim FILE), not by a "
        "camera:\n"
        "the default 6-marker body ([optotrak] markers_mm) moving as the demo hand, 1.5 m in "
        "front of the camera,\n"
        f"0.1 mm of noise, markers hidden now and then; from {start:g} s to {end:g} s the "
        "body is covered (every marker hidden).\n"
        f"{len(frames)} frames at {SAMPLE_RATE_HZ:g} Hz, one a line: time x1 y1 z1 ... x6 y6 "
        "z6 (s, mm); a hidden marker as NDI writes it (-3.697314e+28)."
    )
    with open(path, "w", encoding="ascii") as f:
        f.write("".join(f"# {line}\n" for line in header.splitlines()))
        f.writelines(format_marker_line(frame) for frame in frames)
    return len(frames)


__all__ = [
    "BODY_CENTRE_M",
    "NDI_MISSING_MM",
    "SimulatedOptotrak",
    "SimulatedSource",
    "sample_frames",
    "write_sample",
]

if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit("usage: python -m rx90tui.sim.optotrak_sim FILE (writes the sample marker file)")
    print(f"{write_sample(sys.argv[1])} frames written to {sys.argv[1]}")
