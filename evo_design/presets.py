"""What a search may make of a body: ``--preset human`` (the default of ``search``, ``compare``
and ``evaluate``), adult ranges from published anthropometry, or ``--preset free``, the whole
design box (``bodies.design.FIELDS``).

The human preset (README, "Finding a body", cites each range):

* stature 1.40-1.95 m: the national means of adult stature run from 1.49 m (Guatemalan women)
  to 1.83 m (Dutch men) (NCD Risk Factor Collaboration 2016, eLife 5:e13410); the range adds
  at least 1.3 standard deviations (6.5-7 cm) beyond both ends;
* BMI 17-35 kg/m^2: the WHO classes from mild thinness (17-18.5) to obesity class I (30-35);
* tissue density 920-1160 kg/m^3 for every segment, as it ends up (``density`` x ``weight``):
  the span of Dempster's (1955) cadaver segment densities, from the thorax with its lungs
  (0.92 g/cm^3) to the hand (1.16);
* and, our choice rather than a published range, segment lengths 0.85-1.15x and thicknesses
  0.8-1.3x the phenotype's, strength (``gear``, relative to a typical person of the build,
  ``bodies.strength``) 0.5-2x, joint friction up to 5 N*m. The phenotype keeps Anny's adult
  box; ``height`` and ``weight`` are left to the stature, BMI and density ranges;
* every motor's strength, ``gear`` x what the build allows (``bodies.strength``), 0.25-4x the
  base body's: ``bodies.strength.LIMIT_RANGE``, the range the simulation clips a torque limit
  to, so that the clip never binds for a body of the preset (the build compounds: a 1.95 m
  muscular body with a thigh 1.3x thick and gear 2 would be 6-7x as strong at the knee by the
  law, and 2x gear would then do nothing). ``gear`` is kept in the part of its range that
  meets it (``Preset.keep_strength``), as ``weight`` is kept where the tissue densities stay
  in range; a build strong (or weak) enough that no gear in 0.5-2 brings a motor inside is
  not a body of the preset.

A search maps each coordinate's [-1, 1] onto the preset's range of its field, projects the
design onto the preset's constraints (merged under the user's ``--constrain``, which wins per
property), keeps its tissue densities in range and, last (the projection moves the height,
which moves the build's strength), its motors' strengths (``SearchSpace.resolve``).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Iterable

from bodies import ACTUATED_JOINTS, FIELDS, Design
from bodies.strength import LIMIT_RANGE, strength_factors
from evo_design.errors import OptionError

PRESET_NAMES = ("human", "free")
DEFAULT_PRESET = "human"
"""What the command line uses; a config without a preset (and one saved before presets) is
``free``."""


@dataclass(frozen=True)
class Preset:
    name: str
    bounds: dict[str, tuple[float, float]] = field(default_factory=dict)  # group or key -> range
    constraints: tuple[tuple[str, float, float], ...] = ()  # (property, low, high)
    tissue_density: tuple[float, float] | None = None       # density x weight, kg/m^3
    strength: tuple[float, float] | None = None             # gear x build factor, per motor

    def field_range(self, key: str) -> tuple[float, float]:
        """The range of design field ``key`` under this preset (inside the design bounds)."""
        f = next(f for f in FIELDS if f.key == key)
        lo, hi = self.bounds.get(key, self.bounds.get(key.partition(".")[0], (f.low, f.high)))
        return max(lo, f.low), min(hi, f.high)

    def merged(self, constraints) -> tuple[tuple[str, float, float], ...]:
        """``constraints`` ((property, low, high) triples or ``constraints.Constraint``s) with
        this preset's for every property they leave out."""
        triples = [(c.prop, c.low, c.high) if hasattr(c, "prop") else tuple(c) for c in constraints]
        given = {c[0]: c for c in triples}
        return tuple(given.get(p, (p, lo, hi)) for p, lo, hi in self.constraints) + tuple(
            c for p, c in given.items() if p not in {q for q, _, _ in self.constraints})

    def weight_range(self, design: Design) -> tuple[float, float]:
        """The ``weight`` values that keep every segment's tissue density in range."""
        lo, hi = self.field_range("weight")
        if self.tissue_density is not None:
            density = design.group("density").values()
            lo = max(lo, self.tissue_density[0] / min(density))
            hi = min(hi, self.tissue_density[1] / max(density))
        return lo, hi

    def gear_ranges(self, design: Design) -> dict[str, tuple[float, float]]:
        """Actuated joint -> the ``gear`` values (inside this preset's range) that keep its
        motor's strength, ``gear`` x ``bodies.strength.strength_factors``, inside
        ``strength``; low > high where none does. Without ``strength``: the gear ranges."""
        ranges = {j: self.field_range(f"gear.{j}") for j in ACTUATED_JOINTS}
        if self.strength is None:
            return ranges
        slo, shi = self.strength
        factors = strength_factors(design)
        return {j: (max(lo, slo / factors[j]), min(hi, shi / factors[j]))
                for j, (lo, hi) in ranges.items()}

    def keep_strength(self, design: Design, *, fixed: Iterable[str] = (),
                      symmetric: bool = False) -> tuple[Design, str]:
        """(``design`` with each ``gear`` field moved to the nearest value that keeps its
        motor's strength inside ``strength``, "") or (``design`` unchanged, why no gear in
        the preset's range does: the build alone is too strong or too weak there).
        ``fixed``: gear keys left as they are (the user's ``--fix``; the clip may bind on
        them); ``symmetric``: each R_ gear takes its L_ twin's value, in the range that keeps
        both sides (their builds differ by Anny's mesh, by about 2e-4)."""
        if self.strength is None:
            return design, ""
        fixed = set(fixed)
        ranges = self.gear_ranges(design)
        gear = design.group("gear")
        new: dict[str, float] = {}
        for j in ACTUATED_JOINTS:
            if f"gear.{j}" in fixed or (symmetric and j.startswith("R_")):
                continue
            twins = [t for t in ([j, "R_" + j[2:]] if symmetric and j.startswith("L_") else [j])
                     if f"gear.{t}" not in fixed]
            lo, hi = max(ranges[t][0] for t in twins), min(ranges[t][1] for t in twins)
            if lo > hi * (1 + 1e-12):
                g0, g1 = self.field_range(f"gear.{j}")
                alone = strength_factors(design)[j]
                return design, (f"infeasible: no gear in {g0:g}:{g1:g} keeps the {j} motor "
                                f"within {self.strength[0]:g}-{self.strength[1]:g}x the base "
                                f"body's strength (its build alone gives {alone:.3g}x)")
            g = min(max(gear[j], lo), hi)
            new.update({f"gear.{t}": g for t in twins if g != gear[t]})
        return (design.with_values(new) if new else design), ""

    def outside(self, design: Design) -> list[str]:
        """Why ``design`` is not a body of this preset (its fields only: the constraints on
        height, mass and BMI are the caller's to check with ``constraints.satisfied``)."""
        out = []
        for f in FIELDS:
            lo, hi = self.field_range(f.key)
            v = design[f.key]
            if not lo - 1e-9 * max(1.0, abs(lo)) <= v <= hi + 1e-9 * max(1.0, abs(hi)):
                out.append(f"{f.key} {v:.4g} outside {lo:g}:{hi:g}")
        if self.tissue_density is not None:
            lo, hi = self.tissue_density
            for seg, d in design.group("density").items():
                rho = d * design.weight
                if not lo * (1 - 1e-9) <= rho <= hi * (1 + 1e-9):
                    out.append(f"tissue density of {seg} {rho:.0f} kg/m^3 outside {lo:g}:{hi:g}")
        if self.strength is not None:
            lo, hi = self.strength
            gear = design.group("gear")
            for j, f in strength_factors(design).items():
                s = gear[j] * f
                if not lo * (1 - 1e-9) <= s <= hi * (1 + 1e-9):
                    out.append(f"strength of {j} {s:.3g}x the base body's outside {lo:g}:{hi:g}")
        return out


PRESETS: dict[str, Preset] = {
    "free": Preset("free"),
    "human": Preset(
        "human",
        bounds={"length": (0.85, 1.15), "size": (0.8, 1.3), "density": (920.0, 1160.0),
                "weight": (920.0 / 1160.0, 1160.0 / 920.0), "gear": (0.5, 2.0),
                "friction": (0.0, 5.0)},
        constraints=(("height_m", 1.40, 1.95), ("bmi", 17.0, 35.0)),
        tissue_density=(920.0, 1160.0), strength=LIMIT_RANGE),
}


def preset_named(name: str) -> Preset:
    """The preset called ``name`` (``OptionError`` lists the names otherwise)."""
    try:
        return PRESETS[name]
    except KeyError:
        raise OptionError(f"--preset {name!r}: expected one of {', '.join(PRESET_NAMES)}") from None
