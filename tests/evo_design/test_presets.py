"""The human and free presets: what a search's coordinates span, and what a body must be."""
import dataclasses
import itertools

import numpy as np
import pytest

from bodies import ACTUATED_JOINTS, Design
from bodies.skeleton import BASE_GEAR
from bodies.strength import LIMIT_RANGE, MUSCLE_SEGMENT, strength_factors, torque_limits
from evo_design.constraints import Constraint, satisfied
from evo_design.errors import OptionError
from evo_design.presets import PRESETS, preset_named
from evo_design.report import plausibility
from evo_design.search.cma import CmaConfig
from evo_design.search.common import SearchSpace
from evo_design.search.ppo import PpoConfig

HUMAN = PRESETS["human"]


def test_the_base_body_is_human_and_the_free_box_has_no_outside():
    assert HUMAN.outside(Design.default()) == []
    assert plausibility(Design.default())["outside_preset"] == ""
    wild = Design.default().with_values({"size.L_Elbow": 2.0, "density.Head": 3000.0})
    assert PRESETS["free"].outside(wild) == []
    reasons = plausibility(wild)["outside_preset"]
    assert "size.L_Elbow 2 outside 0.8:1.3" in reasons
    assert "tissue density of Head 3000 kg/m^3 outside 920:1160" in reasons
    short = plausibility(Design.default().with_values({"height": 0.8}))["outside_preset"]
    tiny = plausibility(Design.default().with_values(
        {"height": 0.8, "beta.height": 0.0}))["outside_preset"].split("; ")
    # 1.03 m tall, and too weak for its toes and hands even at gear 1 (0.225x, 0.244x)
    assert short == "" and tiny[-1].startswith("height_m 1.03")
    assert tiny[:-1] and all(r.startswith("strength of ") and r.endswith("outside 0.25:4")
                             for r in tiny[:-1])
    assert "strength of L_Toe 0.225x the base body's outside 0.25:4" in tiny
    with pytest.raises(OptionError, match="expected one of human, free"):
        preset_named("elf")


def test_the_users_constraint_wins_over_the_presets():
    assert CmaConfig(preset="human").constraints == (("height_m", 1.40, 1.95), ("bmi", 17.0, 35.0))
    c = PpoConfig(preset="human", constraints=(("height_m", 1.65, 1.9), ("mass_kg", 60, 90)))
    assert c.constraints == (("height_m", 1.65, 1.9), ("mass_kg", 60.0, 90.0), ("bmi", 17.0, 35.0))
    assert CmaConfig(preset="free").constraints == ()


def test_the_apis_search_defaults_are_the_command_lines():
    """Every method's config built with no arguments is the one `search` builds from its
    default options: the human preset, the symmetric half, one budget (one place defines
    them: presets.DEFAULT_PRESET, search.common.DEFAULT_SYMMETRIC / DEFAULT_BUDGET)."""
    from dataclasses import asdict
    from evo_design.cli.parser import build_parser
    from evo_design.cli.search_cmd import method_config
    from evo_design.search import METHODS
    from evo_design.search.common import DEFAULT_SYMMETRIC
    assert DEFAULT_SYMMETRIC is True
    for name, method in METHODS.items():
        args = build_parser().parse_args(["search", "--clip", "humanoid3d_walk", "--method", name])
        cli = method_config(args, name, args.seed)
        api = method._attr(method.config_class)()
        assert asdict(api) == asdict(cli), name
        assert api.preset == "human" and api.symmetric is True
        assert api.constraints == (("height_m", 1.40, 1.95), ("bmi", 17.0, 35.0))
        compare = build_parser().parse_args(["compare", "--clip", "humanoid3d_walk",
                                             "--budget", str(api.budget)])
        assert asdict(method_config(compare, name, 0)) == asdict(api), name
    # the flags still choose either view
    for flag, symmetric in (("--asymmetric", False), ("--symmetric", True)):
        args = build_parser().parse_args(["search", "--clip", "humanoid3d_walk", flag])
        assert method_config(args, "cma", 0).symmetric is symmetric


def test_the_free_space_is_the_design_box():
    space = SearchSpace(symmetric=True)
    rng = np.random.default_rng(3)
    for _ in range(5):
        x = rng.uniform(-1.2, 1.2, space.dimension)
        assert space.design(x) == Design.from_normalized(x, symmetric=True, clip=True)


@pytest.mark.parametrize("symmetric", [True, False])
def test_human_coordinates_give_human_bodies_or_a_reason(symmetric):
    space = SearchSpace.of(CmaConfig(symmetric=symmetric, preset="human"))
    assert space.design(space.x0()) == Design.default()
    cons = [Constraint(*c) for c in HUMAN.constraints]
    rng = np.random.default_rng(11)
    kept = 0
    for _ in range(30):
        design, why = space.resolve(rng.uniform(-1.5, 1.5, space.dimension))
        if why:
            assert why.startswith("infeasible: ")
            continue
        kept += 1
        assert HUMAN.outside(design) == [] and satisfied(design, cons)
    assert kept >= 15
    # each coordinate's ends are its field's ends under the preset
    lo, hi = space.design(-np.ones(space.dimension)), space.design(np.ones(space.dimension))
    assert lo["size.L_Elbow"] == pytest.approx(0.8) and hi["size.L_Elbow"] == pytest.approx(1.3)
    assert hi["gear.L_Knee"] == pytest.approx(2.0) and lo["friction.Neck"] == pytest.approx(0.0)


def test_a_fixed_field_is_kept_even_outside_the_preset():
    space = SearchSpace.of(CmaConfig(symmetric=True, preset="human", fixed=(("gear.all", 3.0),)))
    design, why = space.resolve(np.zeros(space.dimension))
    assert why == "" and design["gear.L_Hip"] == 3.0


_PHENOTYPE_CORNERS = [dict(zip(("gender", "age", "muscle", "height", "proportions"), c))
                      for c in itertools.product((0.0, 1.0), (0.5, 1.0), (0.0, 1.0), (0.0, 1.0),
                                                 (0.0, 1.0))]


def _corner(phenotype: dict, strong: bool) -> Design:
    """A corner of the human preset for the strength product gear x s^3 x k^3 x l^3 x M x the
    phenotype's shape (``bodies.strength``): every field it grows with at its top (strong) or
    bottom (weak) end: gear, the height scale (the projection then brings the stature into
    1.40-1.95 m), the thickness of every segment that holds a motor's muscles, and the
    length of the two segments scaled whole (pelvis, chest)."""
    values = {f"beta.{p}": v for p, v in phenotype.items()}
    values.update({"height": 1.25 if strong else 0.8, "gear.all": 2.0 if strong else 0.5})
    values.update({f"size.{s}": 1.3 if strong else 0.8 for s in set(MUSCLE_SEGMENT.values())})
    values.update({f"length.{s}": 1.15 if strong else 0.85 for s in ("Pelvis", "Spine3")})
    return Design.default().with_values(values)


@pytest.mark.parametrize("strong", [True, False])
def test_no_motor_reaches_the_strength_clip_at_the_human_presets_corners(strong):
    """Without the preset's strength range the clip bound at every feasible corner (gear 2 on
    a thigh 1.3x thick is 4.39x the base body's knee at scale 1); with it a search keeps each
    gear where gear x the build's factor lies inside the clip's range, so the clip never
    binds and gear keeps its effect."""
    lo, hi = LIMIT_RANGE
    feasible = 0
    for phenotype in _PHENOTYPE_CORNERS:
        start = _corner(phenotype, strong)
        space = SearchSpace(symmetric=True, preset="human", constraints=HUMAN.constraints,
                            init=tuple(start.as_flat().items()))
        design, why = space.resolve(space.x0())
        if why:
            assert why.startswith("infeasible: ")
            continue
        feasible += 1
        factors, gear, before = strength_factors(design), design.group("gear"), start.group("gear")
        assert any(not lo <= before[j] * factors[j] <= hi for j in ACTUATED_JOINTS)
        assert HUMAN.outside(design) == []
        limits = torque_limits(design)
        for j in ACTUATED_JOINTS:
            assert lo * (1 - 1e-12) <= gear[j] * factors[j] <= hi * (1 + 1e-12)
            assert limits[j] == pytest.approx(BASE_GEAR[j] * gear[j] * factors[j], rel=1e-12)
            assert 0.5 <= gear[j] <= 2.0 and gear[j] == gear.get("R_" + j[2:], gear[j])
            # the nearest gear that keeps it: unchanged where the start's was inside
            assert gear[j] == pytest.approx(min(max(before[j], lo / factors[j]), hi / factors[j]))
    assert feasible >= 8


def test_gear_keeps_its_effect_where_the_clip_bound():
    """The issue's case: gear 2 on thighs 1.3x thick, the base phenotype at scale 1."""
    space = SearchSpace(symmetric=True, preset="human", constraints=HUMAN.constraints)
    x = space.x0().copy()
    keys = space.keys
    for key, v in (("size.L_Hip", 1.3), ("gear.L_Knee", 2.0)):
        lo, hi = HUMAN.field_range(key)
        x[keys.index(key)] = 2 * (v - lo) / (hi - lo) - 1
    design, why = space.resolve(x)
    factor = strength_factors(design)["L_Knee"]
    assert why == "" and factor == pytest.approx(1.3 ** 3, rel=1e-6)
    assert design["gear.L_Knee"] == pytest.approx(4.0 / factor) == design["gear.R_Knee"]
    assert torque_limits(design)["L_Knee"] == pytest.approx(4.0 * BASE_GEAR["L_Knee"])
    weaker = design.with_values({"gear.L_Knee": 1.5})
    assert torque_limits(weaker)["L_Knee"] == pytest.approx(1.5 * factor * BASE_GEAR["L_Knee"])
    assert HUMAN.outside(design) == [] and HUMAN.outside(design.with_values(
        {"gear.L_Knee": 2.0})) == [f"strength of L_Knee {2 * factor:.3g}x the base body's "
                                   "outside 0.25:4"]


def test_a_build_no_gear_can_bring_inside_is_infeasible_and_a_fixed_gear_is_kept():
    narrow = dataclasses.replace(HUMAN, strength=(0.25, 1.5))    # gear >= 0.5: builds <= 3x
    strong = Design.default().with_values({"size.L_Hip": 1.3, "size.R_Hip": 1.3, "height": 1.2})
    kept, why = narrow.keep_strength(strong)
    assert kept is strong and why.startswith(
        "infeasible: no gear in 0.5:2 keeps the L_Knee motor within 0.25-1.5x the base body's "
        f"strength (its build alone gives {strength_factors(strong)['L_Knee']:.3g}x)")
    same, why = narrow.keep_strength(strong, fixed={"gear.L_Knee", "gear.R_Knee"})
    assert why == "" and same["gear.L_Knee"] == 1.0          # fixed: left, though outside
    assert same["gear.L_Hip"] == pytest.approx(1.5 / 1.2 ** 3, rel=1e-6)   # the hip: brought in
    space = SearchSpace.of(CmaConfig(symmetric=True, preset="human", fixed=(("gear.all", 2.0),)))
    x = space.x0().copy()
    x[space.keys.index("size.L_Hip")] = 1.0
    design, why = space.resolve(x)
    assert why == "" and design["gear.L_Knee"] == 2.0        # the user's, though the clip binds
    assert any(r.startswith("strength of L_Knee ") for r in HUMAN.outside(design))
