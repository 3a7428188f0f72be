"""Offscreen pictures and videos of a clip played kinematically on a body (MuJoCo's renderer).

Headless machines render through EGL (Mesa's software EGL works without a GPU); set
``MUJOCO_GL=osmesa`` to use OSMesa instead. A PNG is a strip of evenly spaced frames; an MP4
plays the clip at its own rate (ffmpeg from the ``imageio-ffmpeg`` wheel).
"""
from __future__ import annotations

import os
from pathlib import Path

import mujoco
import numpy as np

from bodies import Humanoid  # sets MUJOCO_GL=egl on a machine without a display
from controller.clip import Clip
from controller.kinematics import clip_qpos


class RenderError(RuntimeError):
    """No offscreen OpenGL context could be made (the message says what to install or set)."""


def _renderer(model: mujoco.MjModel, height: int, width: int) -> mujoco.Renderer:
    try:
        return mujoco.Renderer(model, height=height, width=width)
    except Exception as err:  # the GL back ends raise assorted types
        raise RenderError(
            f"cannot open an offscreen OpenGL context with MUJOCO_GL={os.environ.get('MUJOCO_GL')!r} "
            f"({err}); install Mesa's EGL (Debian: libegl1 libgl1-mesa-dri) or OSMesa "
            "(libosmesa6) and set MUJOCO_GL=egl or osmesa") from None


def _camera(center: np.ndarray, *, distance: float, azimuth: float) -> mujoco.MjvCamera:
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.lookat[:] = center
    cam.distance = distance
    cam.azimuth = azimuth
    cam.elevation = -12.0
    return cam


def render_frames(clip: Clip, humanoid: Humanoid, frames: np.ndarray, *, height: int = 480,
                  width: int = 480, azimuth: float = 135.0, distance: float = 3.6,
                  follow: bool = True) -> np.ndarray:
    """(len(frames), height, width, 3) uint8 images of the body posed at the given frames.
    The camera looks at the pelvis (``follow``) or at the clip's mean position, from the side."""
    m = humanoid.model
    d = mujoco.MjData(m)
    qpos = clip_qpos(clip, humanoid)
    still = clip.root_pos.mean(axis=0) * np.array([1.0, 1.0, 0.0]) + np.array([0.0, 0.0, 0.9])
    images = np.empty((len(frames), height, width, 3), dtype=np.uint8)
    with _renderer(m, height, width) as r:
        for k, t in enumerate(frames):
            d.qpos[:] = qpos[t]
            mujoco.mj_kinematics(m, d)
            center = np.array([d.qpos[0], d.qpos[1], 0.9]) if follow else still
            r.update_scene(d, camera=_camera(center, distance=distance, azimuth=azimuth))
            images[k] = r.render()
    return images


def save_preview(clip: Clip, humanoid: Humanoid, out: str | Path, *, n_strip: int = 6,
                 height: int = 480, width: int = 480) -> Path:
    """Write ``out``: a PNG strip of ``n_strip`` frames, or an MP4 of the whole clip."""
    import imageio.v3 as iio

    out = Path(out)
    if out.suffix.lower() not in (".png", ".mp4"):
        raise RenderError(f"{out}: the preview must be a .png or an .mp4")
    out.parent.mkdir(parents=True, exist_ok=True)
    suffix = out.suffix.lower()
    if suffix == ".png":
        idx = np.linspace(0, clip.n_frames - 1, min(n_strip, clip.n_frames)).round().astype(int)
        images = render_frames(clip, humanoid, idx, height=height, width=width, follow=False,
                               distance=4.5)
        iio.imwrite(out, np.concatenate(list(images), axis=1))
    else:
        images = render_frames(clip, humanoid, np.arange(clip.n_frames), height=height, width=width)
        _write_mp4(out, images, clip.fps)
    return out


def _write_mp4(out: Path, images: np.ndarray, fps: float) -> None:
    import imageio_ffmpeg

    writer = imageio_ffmpeg.write_frames(str(out), images.shape[2:0:-1], fps=fps, codec="libx264",
                                         pix_fmt_out="yuv420p", macro_block_size=8)
    writer.send(None)
    for img in images:
        writer.send(np.ascontiguousarray(img))
    writer.close()
