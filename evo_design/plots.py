"""The pictures a search leaves behind: the best-return curve (PNG drawn with Pillow; the
project does not depend on matplotlib) and the base and found bodies side by side (MuJoCo's
offscreen renderer, ``controller.motion.render``)."""
from __future__ import annotations

import math
from pathlib import Path
from typing import Sequence

import numpy as np

from bodies import Humanoid
from controller.motion.clip import Clip

_COLOURS = [(31, 119, 180), (214, 39, 40), (44, 160, 44), (148, 103, 189), (255, 127, 14)]


def _ticks(lo: float, hi: float, n: int = 5) -> list[float]:
    """Round tick values covering [lo, hi]."""
    if not hi > lo:
        return [lo]
    raw = (hi - lo) / n
    mag = 10.0 ** math.floor(math.log10(raw))
    step = min((m * mag for m in (1, 2, 2.5, 5, 10) if m * mag >= raw), default=10 * mag)
    start = math.ceil(lo / step) * step
    return [start + k * step for k in range(int((hi - start) / step + 1e-9) + 1)]


def _label(v: float) -> str:
    if v != 0 and (abs(v) >= 1e5 or abs(v) < 1e-2):
        return f"{v:.1e}"
    return f"{v:g}" if abs(v) >= 100 or v == int(v) else f"{v:.2f}"


class _Axes:
    """A white canvas with framed, ticked axes covering the data, and the mapping to pixels."""

    def __init__(self, xs: np.ndarray, ys: np.ndarray, size: tuple[int, int]) -> None:
        from PIL import Image, ImageDraw, ImageFont

        self.W, self.H = size
        self.left, self.right, self.top, self.bottom = 90, 30, 50, 70
        self.img = Image.new("RGB", (self.W, self.H), "white")
        self.draw = ImageDraw.Draw(self.img)
        self.font = ImageFont.load_default(size=14)
        xs = np.asarray(xs, float)
        ys = np.asarray(ys, float)
        ys = ys[np.isfinite(ys)] if np.isfinite(ys).any() else np.zeros(1)
        self.x0, self.x1 = 0.0, float(xs.max()) if xs.size and xs.max() > 0 else 1.0
        y0, y1 = float(ys.min()), float(ys.max())
        if not y1 > y0:
            y0, y1 = y0 - 1.0, y1 + 1.0
        pad = 0.05 * (y1 - y0)
        self.y0, self.y1 = y0 - pad, y1 + pad
        left, right, top, bottom, W, H = self.left, self.right, self.top, self.bottom, self.W, self.H
        draw, px, py = self.draw, self.px, self.py
        for t in _ticks(self.x0, self.x1):
            draw.line([px(t), H - bottom, px(t), H - bottom + 5], fill="black")
            draw.line([px(t), top, px(t), H - bottom], fill=(230, 230, 230))
            draw.text((px(t), H - bottom + 8), _label(t), fill="black", font=self.font, anchor="mt")
        for t in _ticks(self.y0, self.y1):
            draw.line([left - 5, py(t), left, py(t)], fill="black")
            draw.line([left, py(t), W - right, py(t)], fill=(230, 230, 230))
            draw.text((left - 8, py(t)), _label(t), fill="black", font=self.font, anchor="rm")

    def px(self, x: float) -> float:
        return self.left + (x - self.x0) / (self.x1 - self.x0) * (self.W - self.left - self.right)

    def py(self, y: float) -> float:
        return self.H - self.bottom - (y - self.y0) / (self.y1 - self.y0) * (self.H - self.top - self.bottom)

    def steps(self, x: np.ndarray, y: np.ndarray) -> list[tuple[float, float]]:
        """Pixel points of a step curve: the best so far holds until it improves."""
        pts: list[tuple[float, float]] = []
        for i, (a, b) in enumerate(zip(np.asarray(x, float), np.asarray(y, float))):
            if i:
                pts.append((self.px(a), pts[-1][1]))
            pts.append((self.px(a), self.py(b)))
        return pts

    def curve(self, k: int, name: str, x: np.ndarray, y: np.ndarray) -> None:
        colour = _COLOURS[k % len(_COLOURS)]
        pts = self.steps(x, y)
        if len(pts) > 1:
            self.draw.line(pts, fill=colour, width=2)
        elif pts:
            self.draw.ellipse([pts[0][0] - 3, pts[0][1] - 3, pts[0][0] + 3, pts[0][1] + 3],
                              fill=colour)
        self.draw.text((self.left + 10, self.top + 10 + 18 * k), name, fill=colour, font=self.font)

    def band(self, k: int, x: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> None:
        """A translucent step band between ``lo`` and ``hi`` in curve ``k``'s colour."""
        from PIL import Image, ImageDraw
        upper, lower = self.steps(x, hi), self.steps(x, lo)
        if len(upper) < 2:
            return
        layer = Image.new("RGBA", self.img.size, (0, 0, 0, 0))
        ImageDraw.Draw(layer).polygon(upper + lower[::-1], fill=_COLOURS[k % len(_COLOURS)] + (60,))
        self.img.paste(Image.alpha_composite(self.img.convert("RGBA"), layer).convert("RGB"))
        self.draw = ImageDraw.Draw(self.img)

    def save(self, out: Path, *, title: str, xlabel: str, ylabel: str) -> Path:
        from PIL import Image, ImageDraw, ImageFont
        W, H, top, bottom = self.W, self.H, self.top, self.bottom
        self.draw.rectangle([self.left, top, W - self.right, H - bottom], outline="black")
        self.draw.text((W / 2, 20), title, fill="black", font=ImageFont.load_default(size=16),
                       anchor="mm")
        self.draw.text((W / 2, H - 25), xlabel, fill="black", font=self.font, anchor="mm")
        label = Image.new("RGB", (H - top - bottom, 20), "white")
        ImageDraw.Draw(label).text(((H - top - bottom) / 2, 10), ylabel, fill="black",
                                   font=self.font, anchor="mm")
        self.img.paste(label.rotate(90, expand=True), (8, top))
        out.parent.mkdir(parents=True, exist_ok=True)
        self.img.save(out)
        return out


def save_curves(out: str | Path, curves: Sequence[tuple[str, np.ndarray, np.ndarray]], *,
                title: str, xlabel: str = "simulated control steps",
                ylabel: str = "best imitation return", size: tuple[int, int] = (900, 560)) -> Path:
    """Step plots of (label, x, y) curves on one set of axes, written as a PNG."""
    xs = np.concatenate([np.asarray(c[1], float) for c in curves]) if curves else np.zeros(1)
    ys = np.concatenate([np.asarray(c[2], float) for c in curves]) if curves else np.zeros(1)
    axes = _Axes(xs, ys, size)
    for k, (name, x, y) in enumerate(curves):
        axes.curve(k, name, x, y)
    return axes.save(Path(out), title=title, xlabel=xlabel, ylabel=ylabel)


def save_bands(out: str | Path,
               bands: Sequence[tuple[str, np.ndarray, np.ndarray, np.ndarray, np.ndarray]], *,
               title: str, xlabel: str = "simulated control steps",
               ylabel: str = "best imitation return", size: tuple[int, int] = (900, 560)) -> Path:
    """Step curves (label, x, mid, lo, hi), each with a translucent band from ``lo`` to
    ``hi`` (e.g. the mean over seeds with their min-max spread), written as a PNG."""
    xs = np.concatenate([np.asarray(b[1], float) for b in bands]) if bands else np.zeros(1)
    ys = (np.concatenate([np.asarray(v, float) for b in bands for v in b[2:]]) if bands
          else np.zeros(1))
    axes = _Axes(xs, ys, size)
    for k, (_name, x, _mid, lo, hi) in enumerate(bands):
        axes.band(k, x, lo, hi)
    for k, (name, x, mid, _lo, _hi) in enumerate(bands):
        axes.curve(k, name, x, mid)
    return axes.save(Path(out), title=title, xlabel=xlabel, ylabel=ylabel)


def save_bodies(out: str | Path, bodies: Sequence[tuple[str, Humanoid]], *, clip: Clip | None = None,
                height: int = 400, width: int = 320) -> Path:
    """One column per body (labelled): standing in the T-pose seen from the front and from its
    right side, and, with ``clip``, posed at the clip's middle frame (kinematically, its root
    path fitted to that body). Every body is filmed by the same cameras at the same distances,
    so sizes compare."""
    import imageio.v3 as iio
    from PIL import Image, ImageDraw, ImageFont
    from controller.motion.kinematics import clip_qpos
    from controller.sim.reference import fitted_root
    from controller.motion.render import render_qpos

    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    columns = []
    font = ImageFont.load_default(size=18)
    for name, humanoid in bodies:
        m = humanoid.model
        rest = m.qpos0[None].copy()
        rest[0, :2] = 0.0
        rows = []
        for view, azimuth in (("front", 90.0), ("side", 0.0)):   # the body faces -Y
            image = Image.fromarray(render_qpos(m, rest, np.array([0]), height=height, width=width,
                                                azimuth=azimuth, distance=4.8,
                                                look_at=np.array([0.0, 0.0, 1.05]))[0])
            ImageDraw.Draw(image).text((10, height - 28), view, fill=(255, 255, 255), font=font)
            rows.append(np.asarray(image))
        if clip is not None:
            q = clip_qpos(clip, humanoid)
            root = m.joint("root").qposadr[0]
            q[:, root:root + 3] = fitted_root(clip, humanoid)
            t = clip.n_frames // 2
            look = np.array([q[t, root], q[t, root + 1], 0.95])
            rows.append(render_qpos(m, q, np.array([t]), height=height, width=width,
                                    azimuth=135.0, distance=4.0, look_at=look)[0])
        column = Image.fromarray(np.concatenate(rows, axis=0))
        ImageDraw.Draw(column).text((10, 10), f"{name}: {humanoid.mass_kg:.1f} kg, "
                                    f"{humanoid.height_m:.2f} m", fill=(0, 0, 0), font=font)
        columns.append(np.asarray(column))
    iio.imwrite(out, np.concatenate(columns, axis=1))
    return out


_VIRIDIS = [(68, 1, 84), (59, 82, 139), (33, 145, 140), (94, 201, 98), (253, 231, 37)]
"""Anchors of the colour scale archive pictures use (matplotlib's viridis), low to high."""


def _scale_colour(t: float) -> tuple[int, int, int]:
    """The colour of ``t`` in [0, 1] on ``_VIRIDIS``, interpolated linearly."""
    t = min(max(t, 0.0), 1.0) * (len(_VIRIDIS) - 1)
    k = min(int(t), len(_VIRIDIS) - 2)
    a, b = np.array(_VIRIDIS[k], float), np.array(_VIRIDIS[k + 1], float)
    return tuple(int(round(v)) for v in a + (t - k) * (b - a))


def save_archive(out: str | Path, elites: Sequence[tuple[tuple[int, int], float, bool]], *,
                 cells: Sequence[int], ranges: Sequence[tuple[float, float]], title: str,
                 value_label: str = "objective", xlabel: str = "height (m)",
                 ylabel: str = "mass (kg)", size: tuple[int, int] = (860, 660)) -> Path:
    """A quality-diversity archive as a PNG: the grid of ``cells`` (along x, along y) over
    ``ranges`` ((low, high) per axis, in the axes' units), each elite's cell ((i, j), counted
    from the low ends) filled with its value's colour (viridis, the colour bar on the right),
    a white dot on the elites that succeed, empty cells light grey."""
    from PIL import Image, ImageDraw, ImageFont

    W, H = size
    left, right, top, bottom = 90, 170, 50, 70
    img = Image.new("RGB", (W, H), "white")
    draw = ImageDraw.Draw(img)
    font = ImageFont.load_default(size=14)
    (x0, x1), (y0, y1) = ranges
    nx, ny = cells
    px = lambda x: left + (x - x0) / (x1 - x0) * (W - left - right)
    py = lambda y: H - bottom - (y - y0) / (y1 - y0) * (H - top - bottom)
    values = np.array([v for _, v, _ in elites], float)
    finite = values[np.isfinite(values)]
    lo, hi = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
    if not hi > lo:
        lo, hi = lo - 0.5, hi + 0.5
    dx, dy = (x1 - x0) / nx, (y1 - y0) / ny
    for i in range(nx):
        for j in range(ny):
            draw.rectangle([px(x0 + i * dx), py(y0 + (j + 1) * dy), px(x0 + (i + 1) * dx),
                            py(y0 + j * dy)], fill=(238, 238, 238), outline="white")
    for (i, j), v, ok in elites:
        box = [px(x0 + i * dx), py(y0 + (j + 1) * dy), px(x0 + (i + 1) * dx), py(y0 + j * dy)]
        colour = _scale_colour((v - lo) / (hi - lo)) if math.isfinite(v) else (180, 180, 180)
        draw.rectangle(box, fill=colour, outline="white")
        if ok:
            cx, cy, r = (box[0] + box[2]) / 2, (box[1] + box[3]) / 2, 5
            draw.ellipse([cx - r, cy - r, cx + r, cy + r], fill="white", outline="black")
    draw.rectangle([left, top, W - right, H - bottom], outline="black")
    for t in _ticks(x0, x1):
        draw.line([px(t), H - bottom, px(t), H - bottom + 5], fill="black")
        draw.text((px(t), H - bottom + 8), _label(t), fill="black", font=font, anchor="mt")
    for t in _ticks(y0, y1):
        draw.line([left - 5, py(t), left, py(t)], fill="black")
        draw.text((left - 8, py(t)), _label(t), fill="black", font=font, anchor="rm")
    bar_x, bar_top, bar_bottom = W - right + 30, top + 30, H - bottom
    for row in range(int(bar_top), int(bar_bottom) + 1):
        t = (bar_bottom - row) / (bar_bottom - bar_top)
        draw.line([bar_x, row, bar_x + 18, row], fill=_scale_colour(t))
    draw.rectangle([bar_x, bar_top, bar_x + 18, bar_bottom], outline="black")
    for t in _ticks(lo, hi):
        y = bar_bottom - (t - lo) / (hi - lo) * (bar_bottom - bar_top)
        draw.line([bar_x + 18, y, bar_x + 23, y], fill="black")
        draw.text((bar_x + 26, y), _label(t), fill="black", font=font, anchor="lm")
    draw.text((bar_x, top + 8), value_label, fill="black", font=font, anchor="lm")
    r = 5
    lx, ly = left + 10, top - 14
    draw.ellipse([W - right - 190 - r, ly - r, W - right - 190 + r, ly + r], fill="white",
                 outline="black")
    draw.text((W - right - 180, ly), "succeeds on the targets", fill="black", font=font,
              anchor="lm")
    draw.text((lx, 20), title, fill="black", font=ImageFont.load_default(size=16), anchor="lm")
    draw.text(((left + W - right) / 2, H - 25), xlabel, fill="black", font=font, anchor="mm")
    label = Image.new("RGB", (H - top - bottom, 20), "white")
    ImageDraw.Draw(label).text(((H - top - bottom) / 2, 10), ylabel, fill="black", font=font,
                               anchor="mm")
    img.paste(label.rotate(90, expand=True), (8, top))
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    img.save(out)
    return out
