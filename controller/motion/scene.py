"""Scene clips: references that stand on something that is not the floor.

A clip is a scene clip when the body's lowest point stays above ``SCENE_HEIGHT_M`` for longer
than ``SCENE_MIN_S`` in one unbroken stretch (CMU ``01_14`` stands on a climbing frame 1.4 m up
for 3.5 s). A jump or a flip leaves the floor too, but ballistically and briefly: a flight of
1 s would need the pelvis to rise 1.2 m, and the library's longest (a hop, a handspring, the
flips) stay up under 0.45 s. No body can do a scene clip on a floor, so the library keeps such
clips out of its training and test splits (``MotionLibrary``, split ``"scene"``) unless asked
to keep them; the paper removes human-object interaction from its data the same way.

The import measures the rule once, on the base body, after grounding (``import_clip``), and
stores it in the clip's ``meta`` (``scene``, ``high_stretch_s``); ``is_scene`` reads it, or
measures a clip that has none (one saved before the rule existed).
"""
from __future__ import annotations

import numpy as np

from bodies import Humanoid
from controller.motion.clip import Clip
from controller.motion.kinematics import lowest_points
from controller.motion.retarget import default_body

SCENE_HEIGHT_M = 0.25
"""A clip whose lowest point stays above this (m) ... """
SCENE_MIN_S = 1.0
"""... for longer than this (s, one unbroken stretch) stands on something: a scene clip."""


def longest_run(mask: np.ndarray) -> tuple[int, int]:
    """(start, length) of the longest run of True in ``mask`` ((0, 0) when none)."""
    best, start = (0, 0), None
    for t, v in enumerate(np.append(mask, False)):
        if v and start is None:
            start = t
        elif not v and start is not None:
            if t - start > best[1]:
                best = (start, t - start)
            start = None
    return best


def scene_stretch(clip: Clip, humanoid: Humanoid, *,
                  height_m: float = SCENE_HEIGHT_M) -> tuple[float, float]:
    """The longest unbroken stretch (s) in which the body's lowest point stays above
    ``height_m``, and the highest of the lowest point (m) over the clip's frames."""
    low = lowest_points(clip, humanoid)
    _, n = longest_run(low > height_m)
    return n / clip.fps, float(low.max()) if low.size else 0.0


def scene_meta(clip: Clip, humanoid: Humanoid) -> dict:
    """What the import stores in ``clip.meta``: ``scene`` (bool) and ``high_stretch_s``."""
    stretch_s, _ = scene_stretch(clip, humanoid)
    return {"scene": bool(stretch_s > SCENE_MIN_S), "high_stretch_s": round(stretch_s, 3)}


def scene_of(clip: Clip) -> dict:
    """``scene`` and ``high_stretch_s`` of ``clip``: the import's, else measured on the base
    body (a clip saved before the rule existed)."""
    if "scene" in clip.meta and "high_stretch_s" in clip.meta:
        return {"scene": bool(clip.meta["scene"]), "high_stretch_s": float(clip.meta["high_stretch_s"])}
    return scene_meta(clip, default_body())


def is_scene(clip: Clip) -> bool:
    """Whether ``clip`` is a scene clip (``scene_of``)."""
    return scene_of(clip)["scene"]
