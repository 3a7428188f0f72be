"""The AMC motion file format (Acclaim; CMU and HDM05 flavours): ``parse_amc`` reads one against
its ASF skeleton into ``AmcData`` (the raw channels, in file units) and ``write_amc`` writes one.

An AMC file is, after ``:``-directives (``:DEGREES``/``:RADIANS``, ``:FULLY-SPECIFIED``), per
frame a frame number and one line per bone with its dof values in the order of the bone's ASF
``dof`` line (the root's in the ASF ``order``); angles in degrees unless ``:RADIANS`` (or the
ASF's ``angle rad``), translations and lengths in the ASF's length units.
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from controller.motion.formats.asf_file import ASF_SECTIONS, AsfSkeleton, read_asf
from controller.motion.source import MotionFormatError, NotMotionFile, read_text_lines

__all__ = ["AmcData", "parse_amc", "write_amc"]


@dataclass
class AmcData:
    """An AMC file's raw channels: ``values[bone]`` is (T, len(dofs)) in file units (angles in
    ``angle_unit``, translations and lengths in the ASF's length units)."""

    path: str
    skeleton: AsfSkeleton
    frame_numbers: np.ndarray          # (T,) the file's own frame numbers, consecutive
    values: dict[str, np.ndarray]      # bone -> (T, n_dof); every bone with dofs
    angle_unit: str                    # "deg" or "rad"
    missing: list[str] = field(default_factory=list)  # bones with dofs the file never lists (zeros)
    samples_per_second: float | None = None  # the header's ``:SAMPLES-PER-SECOND`` (None: unstated)

    @property
    def n_frames(self) -> int:
        """Number of frames T."""
        return int(self.frame_numbers.shape[0])


def _as_skeleton(skeleton: AsfSkeleton | str | Path) -> AsfSkeleton:
    return skeleton if isinstance(skeleton, AsfSkeleton) else read_asf(skeleton)


def parse_amc(path: str | Path, skeleton: AsfSkeleton | str | Path) -> AmcData:
    """Read an AMC file's channels against ``skeleton``; malformed -> MotionFormatError (line),
    an ASF -> NotMotionFile."""
    path = Path(path)
    skel = _as_skeleton(skeleton)
    text_lines = read_text_lines(path, kind="Acclaim text", keep_final_empty=True)
    nb = len(skel.bone_names)
    index = {n: b for b, n in enumerate(skel.bone_names)}
    width = [len(d) for d in skel.dofs]
    flat: list[list[float]] = [[] for _ in range(nb)]   # values, all frames, per bone
    src: list[list[int]] = [[] for _ in range(nb)]      # the line each frame's values came from
    frames: list[int] = []
    frame_lines: list[int] = []
    angle_unit = None
    rate = None
    counts = [0] * nb

    def close_frame() -> None:
        # Every bone a file lists must be listed in every frame (once): count 0 means the file
        # never lists it (allowed, zeros, warned), anything else must equal the frame count.
        t = len(frames)
        bad = [skel.bone_names[b] for b in range(nb) if counts[b] not in (0, t) and width[b]]
        if bad:
            raise MotionFormatError(path, f"frame {frames[-1]} lacks bone(s) {', '.join(bad[:5])}"
                                          " (truncated?)", line=frame_lines[-1])

    for ln, raw in enumerate(text_lines, start=1):
        tok = raw.split()
        if not tok or tok[0][0] == "#":
            continue
        head = tok[0]
        if head[0] == ":":
            if frames:
                raise MotionFormatError(path, f"header keyword {head[:40]!r} after the first frame", line=ln)
            kw = head.lower()
            if kw in ASF_SECTIONS:
                raise NotMotionFile(f"{path}: an ASF skeleton, not AMC motion")
            if kw == ":degrees":
                angle_unit = "deg"
            elif kw == ":radians":
                angle_unit = "rad"
            elif kw == ":samples-per-second":
                try:
                    rate = float(tok[1])
                except (IndexError, ValueError):
                    raise MotionFormatError(path, f"{head} needs a number of frames per second, "
                                                  f"got {' '.join(tok[1:])[:40]!r}", line=ln) from None
                if not (np.isfinite(rate) and rate > 0):
                    raise MotionFormatError(path, f"{head} {tok[1]}: the rate must be positive", line=ln)
            continue  # :FULLY-SPECIFIED and other directives change nothing we read
        if len(tok) == 1 and head.isascii() and head.isdigit():
            n = int(head)
            if frames:
                close_frame()
                if n != frames[-1] + 1:
                    raise MotionFormatError(path, f"frame number {n} after {frames[-1]} (frames "
                                                  "must count up by one)", line=ln)
            frames.append(n)
            frame_lines.append(ln)
            continue
        b = index.get(head)
        if b is None:
            what = "bone" if head.isidentifier() else "line"
            raise MotionFormatError(path, f"unknown {what} {head[:40]!r} (not in {skel.path})", line=ln)
        if not frames:
            raise MotionFormatError(path, f"bone {head!r} before the first frame number", line=ln)
        if len(tok) - 1 != width[b]:
            raise MotionFormatError(path, f"bone {head!r} has {len(tok) - 1} values, its dofs "
                                          f"({' '.join(skel.dofs[b]) or 'none'}) need {width[b]}", line=ln)
        if counts[b] == len(frames):
            raise MotionFormatError(path, f"bone {head!r} listed twice in frame {frames[-1]}", line=ln)
        if counts[b] != len(frames) - 1 and width[b]:
            raise MotionFormatError(path, f"bone {head!r} missing from earlier frames", line=ln)
        try:
            flat[b].extend(map(float, tok[1:]))
        except ValueError:
            raise MotionFormatError(path, f"bone {head!r}: not a number in {' '.join(tok[1:])[:60]!r}",
                                    line=ln) from None
        src[b].append(ln)
        counts[b] += 1
    if not frames:
        raise MotionFormatError(path, "no frames (empty or not an AMC file)", line=len(text_lines))
    close_frame()

    T = len(frames)
    values, missing = {}, []
    for b, name in enumerate(skel.bone_names):
        if not width[b]:
            continue
        if counts[b] == 0:
            missing.append(name)
            values[name] = np.zeros((T, width[b]))
            continue
        arr = np.asarray(flat[b], float).reshape(T, width[b])
        bad = np.flatnonzero(~np.isfinite(arr).all(axis=1))
        if bad.size:
            raise MotionFormatError(path, f"bone {name!r}: non-finite value", line=src[b][bad[0]])
        values[name] = arr
    return AmcData(path=str(path), skeleton=skel, frame_numbers=np.asarray(frames),
                   values=values, angle_unit=angle_unit or skel.angle_unit, missing=missing,
                   samples_per_second=rate)


def write_amc(path: str | Path, skeleton: AsfSkeleton, frames: AmcData | Mapping[str, np.ndarray],
              *, frame_numbers: np.ndarray | None = None, angle_unit: str | None = None) -> None:
    """Write per-bone dof values (bone -> (T, n_dof), file units) as an AMC file for
    ``skeleton``, with exact (shortest round-trip) decimals so that parsing it back returns
    the same numbers."""
    if isinstance(frames, AmcData):
        values = frames.values
        frame_numbers = frames.frame_numbers if frame_numbers is None else frame_numbers
        angle_unit = angle_unit or frames.angle_unit
    else:
        values = {k: np.asarray(v, float) for k, v in frames.items()}
    angle_unit = angle_unit or skeleton.angle_unit
    bones = [(n, d) for n, d in zip(skeleton.bone_names, skeleton.dofs) if d and n in values]
    unknown = sorted(set(values) - set(skeleton.bone_names))
    if unknown or not bones:
        raise ValueError(f"write_amc: bones {unknown or 'none'} do not match {skeleton.path}")
    T = values[bones[0][0]].shape[0]
    for n, d in bones:
        if values[n].shape != (T, len(d)):
            raise ValueError(f"write_amc: {n} values have shape {values[n].shape}, expected ({T}, {len(d)})")
    numbers = np.arange(1, T + 1) if frame_numbers is None else np.asarray(frame_numbers)
    if numbers.shape != (T,):
        raise ValueError(f"write_amc: {numbers.shape[0]} frame numbers for {T} frames")
    out = [f"#!OML:ASF {skeleton.path}", ":FULLY-SPECIFIED",
           ":DEGREES" if angle_unit == "deg" else ":RADIANS"]
    rows = {n: [" ".join(map(repr, r)) for r in values[n].tolist()] for n, _ in bones}
    for t in range(T):
        out.append(str(int(numbers[t])))
        out.extend(f"{n} {rows[n][t]}" for n, _ in bones)
    Path(path).write_text("\n".join(out) + "\n")
