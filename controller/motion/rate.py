"""The capture rate of an imported file, and why: the file's own, unless it is a known wrong one.

The rule (``capture_rate``):
  * ``--fps`` (``ImportOptions.fps``) overrides everything ("option");
  * otherwise the file's own rate is the rate: a BVH's ``Frame Time``, an AMC's
    ``:SAMPLES-PER-SECOND``, DeepMimic's frame durations, AMASS's ``mocap_framerate``, an
    HDM05 name's ``_120`` ("header", "frame durations", "name");
  * one known wrong header is corrected: the cgspeed / outworldz BVH conversions of the CMU
    database (recognised by their skeletons, ``is_cgspeed_rig``) write ``Frame Time .0083333``
    (120 Hz) for every trial, also for the trials CMU captured at 60; a file with such a
    skeleton, that header, and a name of a trial that ``data/cmu_trials.csv`` lists at another
    rate plays at the table's rate ("cmu-table: ...");
  * an AMC that states no rate and is named like a CMU trial takes the table's rate (CMU's AMC
    files state none); one that is not gets 120 Hz, with a warning ("default: ...").
A file named like a CMU trial whose header disagrees with the table in any other way (another
rig, another header rate: a re-export, a resampled copy) keeps its header, with a warning: the
name alone decides nothing.
"""
from __future__ import annotations

from controller.motion.categories import cmu_fps, cmu_trial_id
from controller.motion.source import SourceMotion

__all__ = ["CGSPEED_HEADER_FPS", "capture_rate", "is_cgspeed_rig", "rate_kind"]

CGSPEED_HEADER_FPS = 120.0
"""The rate every cgspeed / outworldz CMU conversion's header states (``Frame Time .0083333``)."""

_HEADER_TOLERANCE = 0.05
"""Frames per second within which a header rate counts as ``CGSPEED_HEADER_FPS`` (the header's
.0083333 is 120.0005 Hz)."""

_CGSPEED_SIGNATURES = (
    frozenset({"LHipJoint", "RHipJoint", "LeftUpLeg", "LowerBack", "LeftFingerBase"}),  # MotionBuilder-friendly
    frozenset({"LHipJoint", "RHipJoint", "LeftHip", "LeftKnee", "lowerback"}),           # 3ds Max-friendly
    frozenset({"hip", "abdomen", "chest", "lButtock", "rButtock", "lThigh", "lShin"}),  # Daz / Second Life
)
"""Joint names that together mark one of the three cgspeed conversions of CMU's ASF/AMC files
(CMU's Acclaim ``lhipjoint`` bone kept as ``LHipJoint``, or the Daz-friendly ``lButtock``)."""


def is_cgspeed_rig(joint_names: list[str]) -> bool:
    """Whether the skeleton is one of the cgspeed / outworldz BVH conversions of CMU's data."""
    names = set(joint_names)
    return any(sig <= names for sig in _CGSPEED_SIGNATURES)


def capture_rate(motion: SourceMotion, *, override: float | None = None) -> tuple[float, str, list[str]]:
    """(frames per second, why, warnings) for ``motion`` as read (``motion.fps`` and
    ``motion.fps_from`` from its reader), by the rule in the module docstring. ``why`` starts
    with its kind (``rate_kind``): "option", "header", "frame durations", "name", "file",
    "cmu-table: ..." or "default: ..."."""
    if override is not None:
        return float(override), "option", []
    trial = cmu_trial_id(motion.name)
    table = cmu_fps(motion.name) if trial else None
    own = float(motion.fps)
    if motion.fmt == "amc" and motion.fps_from == "default":
        if table is not None:
            return table, f"cmu-table: an AMC states no rate; CMU captured {trial} at {table:g}", []
        return own, f"default: the AMC states no rate; {own:g} assumed", [
            f"the file states no frame rate: {own:g} frames per second assumed (pass --fps if not)"]
    if table is None or abs(table - own) < _HEADER_TOLERANCE:
        return own, motion.fps_from, []
    if (motion.fmt == "bvh" and abs(own - CGSPEED_HEADER_FPS) < _HEADER_TOLERANCE
            and is_cgspeed_rig(motion.joint_names)):
        return table, (f"cmu-table: header says {CGSPEED_HEADER_FPS:g} for a trial captured at "
                       f"{table:g} (a cgspeed CMU conversion)"), [
            f"the header's {CGSPEED_HEADER_FPS:g} frames per second is the cgspeed conversions' "
            f"known error: CMU captured {trial} at {table:g}, which is used"]
    return own, motion.fps_from, [
        f"named like CMU trial {trial} (captured at {table:g} frames per second) but the file says "
        f"{own:g}, which is used (not a known wrong header; pass --fps if the file is wrong)"]


def rate_kind(why: str) -> str:
    """The kind of a ``capture_rate`` reason: its words before any colon."""
    return why.split(":", 1)[0]
