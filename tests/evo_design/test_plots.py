"""bodies.png: base and found body at one scale, front and side."""
import imageio.v3 as iio
import numpy as np

from bodies import Design, build_humanoid
from evo_design.plots import save_bodies


def _body_rows(panel: np.ndarray) -> int:
    """Image rows in which some pixel is the body's skin colour (0.80 0.62 0.52, lit)."""
    return int(np.count_nonzero(_mask(panel).any(axis=1)))


def test_bodies_png_shows_front_and_side_at_one_scale(tmp_path):
    base, small = build_humanoid(Design.default()), build_humanoid(Design({"height": 0.8}))
    out = save_bodies(tmp_path / "bodies.png", [("base", base), ("found", small)], height=300,
                      width=240)
    image = iio.imread(out)
    assert image.shape[:2] == (600, 480)      # two rows (front, side), one column per body
    for row in (0, 1):
        b = _body_rows(image[row * 300:(row + 1) * 300, :240])
        s = _body_rows(image[row * 300:(row + 1) * 300, 240:])
        assert b > 100 and abs(s / b - 0.8) < 0.08, (row, b, s)
    front, side = image[:300, :240], image[300:, :240]
    width = lambda p: int(np.count_nonzero(_mask(p).any(axis=0)))
    assert width(front) > 1.5 * width(side)   # arms spread across the front view


def _mask(panel):
    r, g, b = (panel[..., i].astype(int) for i in range(3))
    return (r > g + 20) & (g > b) & (r > 90)
