"""Phases of a reference clip that training may start episodes in: its take-offs.

A take-off is the last frame on the floor before a flight: the body's lowest point (over every
segment's hull, on the base body) at most ``FLOOR_M`` above the floor at that frame and above it
for the next ``MIN_FLIGHT_FRAMES`` frames or more. Flips, jumps, jump kicks and handsprings
have them; a walk or a cartwheel done hand over hand has none. The shipped controller fails
the backflip at its take-off, not in the air (it sinks too low in the crouch and leaves the
floor too slow to turn over, ``scripts/trace_rollout.py``), and a uniform start frame spends
few episodes there: ``EnvConfig.takeoff_start`` starts that fraction of episodes within
``EnvConfig.takeoff_lead`` frames before a take-off of the drawn clip.
"""
from __future__ import annotations

import numpy as np

from controller.motion.clip import Clip
from controller.motion.kinematics import lowest_points
from controller.motion.retarget import default_body
from controller.sim.per_clip import PerClip

FLOOR_M = 0.05
"""A frame whose lowest point is at most this high (m) is on the floor."""
MIN_FLIGHT_FRAMES = 3
"""A take-off leads into at least this many frames off the floor (0.1 s at 30 Hz)."""

_TAKEOFFS = PerClip(maxsize=4096)


def takeoff_frames(clip: Clip, *, floor_m: float = FLOOR_M,
                   min_flight: int = MIN_FLIGHT_FRAMES) -> np.ndarray:
    """Frames (sorted, int) at which ``clip`` leaves the floor for a flight of at least
    ``min_flight`` frames, measured on the base body."""
    low = lowest_points(clip, default_body())
    up = low > floor_m
    out = []
    for t in range(len(up) - min_flight):
        if not up[t] and up[t + 1:t + 1 + min_flight].all():
            out.append(t)
    return np.array(out, dtype=np.int64)


def clip_takeoffs(clip: Clip) -> np.ndarray:
    """``takeoff_frames`` of ``clip``, computed once per clip object in the process."""
    return _TAKEOFFS.get(clip, None, lambda: takeoff_frames(clip))


def takeoff_start(clip: Clip, rng: np.random.Generator, *, lead: int) -> int | None:
    """A start frame up to ``lead`` frames before one of ``clip``'s take-offs (drawn
    uniformly, both), or None when the clip has none."""
    frames = clip_takeoffs(clip)
    if not frames.size:
        return None
    t0 = int(frames[rng.integers(frames.size)])
    return int(np.clip(t0 - rng.integers(lead + 1), 0, clip.n_frames - 2))
