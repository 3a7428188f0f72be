"""Property test: every design inside the bounds compiles, starts clear of itself and of the
floor, lands on both feet and simulates 2 s held by PD without anything exploding."""
import numpy as np
import pytest

from bodies import Design, build_humanoid
from physics_checks import hold_with_pd

N_DESIGNS = 200
CHUNKS = 4


def _problems(design: Design) -> list[str]:
    h = build_humanoid(design)
    r = hold_with_pd(h, lift_m=0.02, seconds=2.0)
    out = []
    if not r.finite:
        out.append("NaN or infinite state")
    if r.warnings:
        out.append(f"MuJoCo warnings {r.warnings}")
    if r.max_speed > 20.0:
        out.append(f"a body moved at {r.max_speed:.1f} m/s")
    late = {s: t for s, t in r.feet_touch_s.items() if t is None or t > 0.2}
    if late:
        out.append(f"feet not on the floor within 0.2 s: {late}")
    if r.start_penetrations:
        out.append(f"starts inside itself or the floor: {r.start_penetrations}")
    return out


@pytest.mark.parametrize("chunk", range(CHUNKS))
def test_random_designs_compile_land_and_stay_finite(chunk):
    rng = np.random.default_rng(20261213)
    designs = [Design.random(rng) for _ in range(N_DESIGNS)]
    per = N_DESIGNS // CHUNKS
    failures = []
    for k in range(chunk * per, (chunk + 1) * per):
        problems = _problems(designs[k])
        if problems:
            failures.append(f"design #{k}: {'; '.join(problems)}\n{designs[k].to_json()}")
    assert not failures, "\n".join(failures)


def test_extreme_corners_of_the_box():
    """All fields at their lows, all at their highs, and the two alternating."""
    n = len(Design.default().normalized())
    corners = [-np.ones(n), np.ones(n), np.resize([-1.0, 1.0], n), np.resize([1.0, -1.0], n)]
    failures = [f"corner {i}: {p}" for i, x in enumerate(corners)
                for p in [_problems(Design.from_normalized(x))] if p]
    assert not failures, "\n".join(failures)
