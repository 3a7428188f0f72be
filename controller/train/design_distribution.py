"""The distribution of bodies the controller trains on: mostly near the base body, some far,
so that one policy is conditioned on the design (``DesignDistribution.sample``).

Draws, in the normalised [-1, 1] design space (``bodies.design``):
  base   the default body;
  near   base + N(0, ``near_sigma``) on every field;
  shape  phenotype (beta), weight and height uniform over their bounds, the per-segment
         fields near the base (this spans adult heights ~1.5-2.1 m and masses ~45-140 kg);
  far    every field uniform over its bounds (the whole box a design search explores).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bodies.design import FIELDS, Design

_GLOBAL = np.array([f.key.startswith("beta.") or f.key in ("weight", "height") for f in FIELDS])
_BASE_X = Design.default().normalized()


@dataclass(frozen=True)
class DesignDistribution:
    p_base: float = 0.2        # the default body
    p_near: float = 0.3        # base + Gaussian noise on every field
    p_shape: float = 0.3       # phenotype/weight/height uniform, segments near the base
    p_far: float = 0.2         # uniform over the whole bounds box
    near_sigma: float = 0.15   # std of the noise, in normalised units

    def __post_init__(self) -> None:
        p = np.array([self.p_base, self.p_near, self.p_shape, self.p_far])
        if np.any(p < 0) or not np.isclose(p.sum(), 1.0):
            raise ValueError(f"the four probabilities must be >= 0 and sum to 1, got {p.tolist()}")

    def sample(self, rng: np.random.Generator) -> Design:
        kind = rng.choice(4, p=[self.p_base, self.p_near, self.p_shape, self.p_far])
        if kind == 0:
            return Design.default()
        near = _BASE_X + rng.normal(0.0, self.near_sigma, _BASE_X.shape)
        if kind == 1:
            x = near
        elif kind == 2:
            x = np.where(_GLOBAL, rng.uniform(-1.0, 1.0, _BASE_X.shape), near)
        else:
            x = rng.uniform(-1.0, 1.0, _BASE_X.shape)
        return Design.from_normalized(x, clip=True)

    __call__ = sample
