"""Constraints a user puts on a found body's properties (``--constrain PROP=LO:HI``), and how a
search meets them: each design is projected onto them, and one that cannot be is infeasible.

The properties are ``height_m`` (standing height, m), ``mass_kg`` (kg) and ``bmi`` (kg/m^2).
Height is ``height`` (the design's global scale) times the height at scale 1, and mass is
``weight`` x ``height``^3 times the mass at scale 1 (``bodies.measures``), so the projection
changes those two fields only, as little as it can: first ``height`` to the nearest value that
puts the height in range, then ``weight`` to the nearest value that puts mass and BMI in
range. A design for which no ``height`` (or, with it, no ``weight``) inside the design bounds
does (or whose ``height``/``weight`` the user fixed outside what the range needs) is
infeasible, with the reason; a search scores it without simulating it and never returns it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Iterable

from bodies import FIELDS, Design
from bodies.measures import measure
from evo_design.errors import OptionError

PROPERTIES = ("height_m", "mass_kg", "bmi")
"""What a constraint may bound."""

_BOUNDS = {f.key: (f.low, f.high) for f in FIELDS}


@dataclass(frozen=True)
class Constraint:
    prop: str     # one of PROPERTIES
    low: float
    high: float

    def __post_init__(self) -> None:
        if self.prop not in PROPERTIES:
            raise OptionError(f"--constrain {self.prop}: the property must be one of "
                              f"{', '.join(PROPERTIES)}")
        if not (math.isfinite(self.low) and math.isfinite(self.high) and 0 < self.low <= self.high):
            raise OptionError(f"--constrain {self.prop}={self.low:g}:{self.high:g}: expected "
                              "0 < LO <= HI")

    def text(self) -> str:
        return f"{self.prop}={self.low:g}:{self.high:g}"


def parse_constraints(items: Iterable[str]) -> tuple[Constraint, ...]:
    """``["height_m=1.65:1.95", "bmi=18.5:30"]`` -> Constraints (one per property)."""
    out: dict[str, Constraint] = {}
    for item in items:
        prop, eq, span = item.partition("=")
        lo, colon, hi = span.partition(":")
        if not eq or not colon:
            raise OptionError(f"--constrain {item!r}: expected PROP=LO:HI, e.g. height_m=1.65:1.95")
        try:
            low, high = float(lo), float(hi)
        except ValueError:
            raise OptionError(f"--constrain {item!r}: LO and HI must be numbers") from None
        c = Constraint(prop.strip(), low, high)
        if c.prop in out:
            raise OptionError(f"--constrain {c.prop} is given twice")
        out[c.prop] = c
    return tuple(out[p] for p in PROPERTIES if p in out)


TOLERANCE = 1e-9
"""Relative slack under which a value counts as inside its range (a projected design's own
measures land on the range's edge up to rounding, and are left there)."""


def _clamp_range(lo: float, hi: float, key: str) -> tuple[float, float]:
    blo, bhi = _BOUNDS[key]
    return max(lo, blo), min(hi, bhi)


def _nearest(v: float, lo: float, hi: float) -> float:
    """v where it lies in [lo, hi] (up to ``TOLERANCE``), else the nearer end."""
    if lo * (1 - TOLERANCE) <= v <= hi * (1 + TOLERANCE):
        return v
    return min(max(v, lo), hi)


def project(design: Design, constraints: Iterable[Constraint], *,
            fixed: Iterable[str] = (),
            weight_range: tuple[float, float] | None = None) -> tuple[Design, str]:
    """(the design moved onto the constraints, "") or (``design`` unchanged, why it cannot
    be); ``fixed``: fields the projection may not change (the search's ``--fix`` keys);
    ``weight_range``: where ``weight`` may go (default: its design bounds; a preset's
    tissue densities narrow it, ``presets.Preset.weight_range``)."""
    constraints = {c.prop: c for c in constraints}
    if not constraints:
        return design, ""
    fixed = set(fixed)
    m = measure(design)
    h, w = design.height, design.weight
    h1 = m.height_m / h                      # height at scale 1, m
    m1 = m.mass_kg / (w * h ** 3)            # mass at weight 1 and scale 1, kg
    lo, hi = _clamp_range(-math.inf, math.inf, "height")
    if "height_m" in constraints:
        c = constraints["height_m"]
        lo, hi = max(lo, c.low / h1), min(hi, c.high / h1)
    if "height" in fixed:
        lo, hi = max(lo, h), min(hi, h)
    if lo > hi:
        return design, (f"infeasible: no height scale in the bounds puts height_m in "
                        f"{constraints['height_m'].low:g}:{constraints['height_m'].high:g} "
                        f"(height at scale 1: {h1:.3f} m)" if "height_m" in constraints else
                        "infeasible: the fixed height")
    h2 = _nearest(h, lo, hi)
    lo, hi = _clamp_range(-math.inf, math.inf, "weight")
    for prop, per_weight in (("mass_kg", m1 * h2 ** 3),
                             ("bmi", m1 * h2 ** 3 / (h1 * h2) ** 2)):
        if prop in constraints:
            c = constraints[prop]
            lo, hi = max(lo, c.low / per_weight), min(hi, c.high / per_weight)
    if "weight" in fixed:
        lo, hi = max(lo, w), min(hi, w)
    if lo > hi:
        wanted = ", ".join(constraints[p].text() for p in ("mass_kg", "bmi") if p in constraints)
        return design, (f"infeasible: no weight scale in the bounds meets {wanted} at height "
                        f"{h1 * h2:.3f} m (mass at weight 1: {m1 * h2 ** 3:.1f} kg)")
    if weight_range is not None:
        lo, hi = max(lo, weight_range[0]), min(hi, weight_range[1])
    if lo > hi:
        wanted = ", ".join(constraints[p].text() for p in ("mass_kg", "bmi") if p in constraints)
        return design, (f"infeasible: no weight scale that keeps the tissue densities in range "
                        f"meets {wanted} at height {h1 * h2:.3f} m (mass at weight 1: "
                        f"{m1 * h2 ** 3:.1f} kg)")
    w2 = _nearest(w, lo, hi)
    if (h2, w2) == (h, w):
        return design, ""
    return design.with_values({"height": h2, "weight": w2}), ""


def satisfied(design: Design, constraints: Iterable[Constraint], *, tol: float = 1e-6) -> bool:
    """Whether ``design``'s measures lie inside every constraint (relative tolerance ``tol``)."""
    m = measure(design)
    values = {"height_m": m.height_m, "mass_kg": m.mass_kg, "bmi": m.bmi}
    return all(c.low * (1 - tol) <= values[c.prop] <= c.high * (1 + tol) for c in constraints)
