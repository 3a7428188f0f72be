"""The human and free presets: what a search's coordinates span, and what a body must be."""
import numpy as np
import pytest

from bodies import Design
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
    assert short == "" and plausibility(Design.default().with_values(
        {"height": 0.8, "beta.height": 0.0}))["outside_preset"].startswith("height_m ")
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
