"""The ``evo-design`` argument parser: every command's options and help, each option group
written once and attached to every command that takes it (the target clips, the search
settings ``search`` and ``compare`` share, the compute options of every command that runs the
frozen controller)."""
from __future__ import annotations

import argparse
from pathlib import Path

from controller.checkpoint import SHIPPED
from controller.sim.rfc import RFC_MODES
from evo_design.cli.compare_cmd import cmd_compare
from evo_design.cli.controller_cmd import cmd_controller_eval, cmd_controller_play
from evo_design.cli.design_cmd import cmd_body, cmd_design
from evo_design.cli.design_for_cmd import DEFAULT_MODEL, cmd_design_for
from evo_design.cli.evaluate_cmd import cmd_categories, cmd_evaluate
from evo_design.cli.export_cmd import cmd_export, cmd_report
from evo_design.cli.motion_cmd import (cmd_motion_check, cmd_motion_import, cmd_motion_list,
                                      cmd_motion_preview)
from evo_design.cli.search_cmd import cmd_search
from evo_design.objectives import OBJECTIVES
from evo_design.presets import DEFAULT_PRESET, PRESET_NAMES
from evo_design.search import METHODS
from evo_design.search.common import DEFAULT_BUDGET
from evo_design.search.map_elites import EMITTERS

DESCRIPTION = (
    "Physically valid character creation: find a humanoid body (shape, weight, height, bone "
    "lengths, segment sizes and densities, joint friction, motor strength) that a frozen, "
    "body-conditioned imitation controller can drive through given motion clips in MuJoCo. "
    "Build and export bodies from designs, import and preview motion clips, score the "
    "controller on clips, search for a body (CMA-ES or the paper's PPO design policy), compare "
    "the two methods, and score CSV files of designs.")


class Formatter(argparse.ArgumentDefaultsHelpFormatter, argparse.RawDescriptionHelpFormatter):
    """Help with every option's default, descriptions kept as written."""


def target_options(parser: argparse.ArgumentParser, *, paths: bool) -> None:
    """The target clips of a search: --clip NAME (repeatable), --category NAME, or (with
    ``paths``) --clips PATH..., and --mirrored."""
    target = parser.add_mutually_exclusive_group(required=True)
    target.add_argument("--clip", action="append", metavar="NAME",
                        help="a clip name as `motion list` shows it (repeatable), or a file")
    target.add_argument("--category", metavar="NAME", help="every clip of a category "
                        "(`evo-design categories` lists them)")
    if paths:
        target.add_argument("--clips", nargs="+", metavar="PATH",
                            help="motion files or folders of them")
    parser.add_argument("--mirrored", action="store_true",
                        help="with --category: include the mirrored copies")


def method_options(p: argparse.ArgumentParser, *, brief: bool, test_clips: bool) -> None:
    """The search settings every method shares (``search`` and ``compare``): --sigma0,
    --popsize, --asymmetric (--symmetric, the default), --fix, --constrain, --init, --preset,
    --objective, (with ``test_clips``) --test-clips, --keep-weight,
    --keep-clips, --no-progress. ``brief``: the shorter help ``compare`` shows."""
    def say(full: str, short: str) -> str:
        return short if brief else full

    p.add_argument("--sigma0", type=float, default=0.3,
                   help=say("CMA-ES initial step size, PPO's initial std (each field spans "
                            "[-1, 1])", "CMA-ES initial step size and PPO's initial std"))
    p.add_argument("--popsize", type=int, default=None,
                   help=say("CMA-ES: candidates per generation (unset: 4 + 3 ln(dimension), "
                            "cma's default); PPO: designs sampled per update (unset: 16)",
                            "CMA-ES candidates per generation / PPO designs per update"))
    side = p.add_mutually_exclusive_group()
    side.add_argument("--asymmetric", action="store_true",
                      help=say("search left and right apart (default: every right-side field "
                               "tied to its left twin, the symmetric half)",
                               "search left and right apart (default: symmetric)"))
    side.add_argument("--symmetric", action="store_true",
                      help="the default, kept for old command lines: the symmetric half")
    p.add_argument("--fix", action="append", default=[], metavar="KEY=VALUE",
                   help=say("keep a design field at VALUE (repeatable; any `body --set` KEY, "
                            "<group>.all too): it leaves the search",
                            "keep a field at VALUE, out of the search (repeatable)"))
    p.add_argument("--constrain", action="append", default=[], metavar="PROP=LO:HI",
                   help=say("keep the body's height_m (m), mass_kg (kg) or bmi (kg/m^2) in "
                            "[LO, HI] (repeatable): each design is projected onto the range "
                            "through its height and weight scales; one that cannot be is "
                            "scored infeasible, not simulated, and never returned",
                            "bound height_m, mass_kg or bmi to [LO, HI] (repeatable)"))
    p.add_argument("--init", default=None, metavar="FILE|DIR",
                   help=say("start from this design instead of the base body: a design JSON "
                            "(`body`'s design.json, a search's best_design.json) or a search "
                            "folder (its best_design.json); a symmetric search mirrors its "
                            "left side; the parsimony pass returns fields to it",
                            "start from a design JSON or a search folder's best design"))
    p.add_argument("--preset", choices=PRESET_NAMES, default=DEFAULT_PRESET,
                   help=say("the ranges a body may take: human (the default), adult stature "
                            "1.40-1.95 m, BMI 17-35, tissue densities 920-1160 kg/m^3, "
                            "segments and strength in human ranges (README: Finding a body); "
                            "free, the whole design box. --constrain overrides its height_m "
                            "and bmi ranges", "human (adult ranges, the default) or free"))
    p.add_argument("--objective", choices=tuple(OBJECTIVES), default="episode",
                   help=say("a clip's score: episode, the return until its first failure "
                            "(the paper's); clip, the return over the whole clip with the body "
                            "put back where it failed; close, the episode's return plus, for a "
                            "clip got through, a bonus that grows as its MPJPE falls",
                            "a clip's score: episode, clip or close (as search --objective)"))
    if test_clips:
        p.add_argument("--test-clips", type=int, default=None, metavar="N",
                       help="evaluate base and found body on only the first N clips of the "
                            "test split (unset: all; 0: none)")
    p.add_argument("--keep-weight", type=float, default=0.0, metavar="W",
                   help="add W x the return on general motion (--keep-clips clips of the "
                        "training split) to the objective"
                        + say(", so the found body keeps what the base body can do (0: the "
                              "targets only, the paper's)", " (0: the targets only)"))
    p.add_argument("--keep-clips", type=int, default=6, metavar="N",
                   help="with --keep-weight: N training clips, the shortest of each category "
                        "in turn, most common first"
                        + say(" (each design costs their frames too)", ""))
    p.add_argument("--parsimony-steps", type=int, default=None, metavar="STEPS",
                   help=say("after the search, spend up to STEPS control steps returning the "
                            "found design's fields that buy no imitation to the base design's "
                            "values (unset: a tenth of --budget; 0: keep the design as found)",
                            "control steps of the parsimony pass (unset: budget / 10; 0: none)"))
    p.add_argument("--parsimony-keep", type=float, default=0.95, metavar="F",
                   help=say("a field goes back to base when the design keeps its success and "
                            "this fraction of the search's gain over the base design",
                            "fraction of the gain a parsimony reset must keep"))
    p.add_argument("--no-progress", action="store_true",
                   help=say("no progress bar", "no progress bars"))


def compute_options(p: argparse.ArgumentParser) -> None:
    """Where the frozen controller runs: --checkpoint, --jobs, --backend, --scheduler, and how
    clips are looked up and scored: --library, --absolute-positions, --include-scene."""
    p.add_argument("--checkpoint", default=str(SHIPPED), metavar="FILE",
                   help="the frozen controller")
    p.add_argument("--jobs", "--workers", dest="jobs", type=int, default=2,
                   help="worker processes (loky)")
    p.add_argument("--backend", choices=("loky", "dask"), default="loky",
                   help="where the rollouts run: local processes, or a Dask cluster")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="with --backend dask: the scheduler, e.g. tcp://10.0.0.5:8786")
    p.add_argument("--library", default=None, metavar="DIR",
                   help="where clip names and categories are looked up (default: the "
                        "checkpoint's training library, else the built-in clips)")
    p.add_argument("--absolute-positions", action="store_true",
                   help="position errors in metres on every body (default: in base-body "
                        "heights, so a small body gets no easier target)")
    p.add_argument("--include-scene", action="store_true",
                   help="keep scene clips (references that stand on something that is not "
                        "the floor, `motion list`'s split 'scene') in categories, the test "
                        "split and the keep clips (default: left out, with a warning)")


def character_options(p: argparse.ArgumentParser) -> None:
    """What ``export`` and ``report`` simulate a search folder's body on: --clip, --library,
    --checkpoint."""
    p.add_argument("--clip", default=None, metavar="NAME",
                   help="the clip the body does (default: the search's first target)")
    p.add_argument("--library", default=None, metavar="DIR",
                   help="where the clip name is looked up (default: the checkpoint's library)")
    p.add_argument("--checkpoint", default=None, metavar="FILE",
                   help="the frozen controller (default: the search's)")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="evo-design", formatter_class=Formatter,
        description=DESCRIPTION)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    body = sub.add_parser(
        "body", formatter_class=Formatter, help="build a design's humanoid and export it",
        description="Build the MuJoCo humanoid of a design and write DIR/humanoid.xml with its "
                    "24 OBJ segment meshes beside it and DIR/design.json. The last stdout line is a "
                    "JSON object with mass_kg, height_m, nbody, njnt, nu, ngeom.")
    body.add_argument("--out", required=True, metavar="DIR", help="output folder")
    body.add_argument("--design", metavar="FILE.json", default=None,
                      help="design to start from (default: the base design)")
    body.add_argument("--set", action="append", metavar="KEY=VALUE",
                      help="change one field, repeatable: weight (total-mass scale), height "
                           "(global scale), beta.<phenotype>, length.<segment>, size.<segment>, "
                           "density.<segment> (kg/m^3), friction.<joint> (N*m), gear.<joint>; "
                           "<group>.all sets a whole group; `evo-design design bounds` lists them")
    body.set_defaults(func=cmd_body)

    design = sub.add_parser(
        "design", formatter_class=Formatter, help="print a design as JSON, or the bounds table",
        description="default: the base design; random: uniform inside the bounds; bounds: every "
                    "field with its base value and bounds.")
    design.add_argument("action", choices=("default", "random", "bounds"))
    design.add_argument("--seed", type=int, default=0, help="seed for `random`")
    design.add_argument("--symmetric", action="store_true",
                        help="for `random`: tie every right-side field to its left twin")
    design.set_defaults(func=cmd_design)

    motion = sub.add_parser("motion", formatter_class=Formatter,
                            help="import, list, preview and check motion clips",
                            description="Motion clips: DeepMimic JSON, BVH, ASF/AMC and AMASS .npz, "
                                        "retargeted onto the 24-joint skeleton at 30 Hz.")
    msub = motion.add_subparsers(dest="motion_command", required=True, metavar="ACTION")
    imp = msub.add_parser("import", formatter_class=Formatter, help="import motion files",
                          description="Import files, folders (recursively) or index files (.list: "
                                      "one path a line) and write one .npz per clip to DIR. Broken "
                                      "files are reported and the rest go on; files that are not "
                                      "motion are skipped. Two files with one name are qualified by "
                                      "their folders (indian/04.bvh -> indian_04.npz); a clip in DIR "
                                      "from another source is never overwritten (that file fails). "
                                      "The rate is the file's own unless it is the cgspeed CMU "
                                      "conversions' wrong 120 Hz header; a rig whose zero pose does "
                                      "not stand gets our T-pose laid on its bones. The last stdout "
                                      "line is a JSON object with imported, failed, skipped, written, "
                                      "categories, fps_sources, fps_corrected, rest_pose_sources, "
                                      "rest_guessed and renamed.")
    imp.add_argument("paths", nargs="+", metavar="PATH")
    imp.add_argument("--out", required=True, metavar="DIR")
    imp.add_argument("--fps", type=float, default=None,
                     help="capture rate to use instead of the file's (default: the file's own; "
                          "the CMU table's for a cgspeed CMU conversion whose header says 120 for "
                          "a trial captured at 60, and for an AMC that states no rate)")
    imp.add_argument("--asf", default=None, metavar="FILE",
                     help="skeleton for AMC files (default: found by subject/actor name)")
    imp.add_argument("--mirror", action="store_true", help="also write left-right mirrored copies")
    imp.add_argument("--no-limits", action="store_true",
                     help="keep poses outside the skeleton's joint limits as they are (a "
                          "simulated motion, e.g. `export --bvh`'s, passes MuJoCo's soft "
                          "limits a little; by default poses are projected into them)")
    imp.add_argument("--clean-contacts", action="store_true",
                     help="move each pose out of self-interpenetration on the base body, the "
                          "least change with standing feet held (off by default until the "
                          "controller is trained on cleaned references)")
    imp.add_argument("--jobs", type=int, default=2, help="worker processes")
    imp.add_argument("--cache", default=str(Path.home() / ".cache" / "evo-design" / "clips"),
                     help="cache of imported clips")
    imp.add_argument("--no-cache", action="store_true", help="import afresh, write no cache")
    imp.set_defaults(func=cmd_motion_import)

    lst = msub.add_parser("list", formatter_class=Formatter, help="list clips",
                          description="List clips with category, frames, seconds and split; DIR "
                                      "holds motion files or imported clips (default: the "
                                      "built-in DeepMimic clips).")
    lst.add_argument("dir", nargs="?", default=None, metavar="DIR")
    lst.add_argument("--mirror", action="store_true", help="include mirrored copies")
    lst.add_argument("--include-scene", action="store_true",
                     help="give scene clips their train/test split (default: split 'scene', "
                          "kept out of training and testing)")
    lst.set_defaults(func=cmd_motion_list)

    prev = msub.add_parser("preview", formatter_class=Formatter, help="render a clip",
                           description="Render CLIP played kinematically on the default body: a "
                                       "PNG strip of frames or an MP4 video. CLIP is a motion or "
                                       "clip file, or a clip name as `motion list` shows it.")
    prev.add_argument("clip", metavar="CLIP")
    prev.add_argument("--out", required=True, metavar="FILE.png|FILE.mp4")
    prev.add_argument("--library", default=None, metavar="DIR",
                      help="where to look CLIP up by name (default: the built-in clips)")
    prev.set_defaults(func=cmd_motion_preview)

    chk = msub.add_parser(
        "check", formatter_class=Formatter, help="measure how physically valid clips are",
        description="Pose the base body kinematically at every frame of each clip (imported "
                    "through the clip cache) and measure, per clip: frames; max_penetration_mm and "
                    "p95_penetration_mm, the deepest interpenetration of two segments that the "
                    "simulation lets collide (MuJoCo's collision on the posed model, floor "
                    "aside), its maximum and 95th percentile over frames, and the worst pair "
                    "(e.g. L_Wrist-Spine1); joint_limit_excess_deg, how far a hinge angle goes "
                    "past the model's range, and which hinge; stance_foot_median_mm and _max_mm, "
                    "the standing foot's height above the floor; scene, true when the body's "
                    "lowest point stays above 0.25 m for over 1 s (standing on something that "
                    "is not the floor: no jump is that long); source_fps and fps_source, the "
                    "rate the import used and why; rest_pose, how the rest pose was found "
                    "(zero pose, t-pose frame, offsets, motion frame), a guessed one flagged "
                    "GUESSED, on stderr and in the summary's rest_guessed. Each clip is measured as "
                    "imported (cleaned false, moved_mm 0, the JSON's `before` the same figures); "
                    "with --clean-contacts, after the import's cleaning step (`motion import "
                    "--clean-contacts`: poses moved out of self-interpenetration, standing feet "
                    "held), `before` the clip as imported and moved_mm the mean distance its "
                    "joints moved. Files that fail are reported and the "
                    "rest go on (exit 1). The last stdout line is a JSON object: clips, failed "
                    "(spec and error), median_ and p95_max_penetration_mm over clips, the 5 "
                    "worst clips with their pairs, the scene clips, the largest joint-limit "
                    "excess, seconds.")
    chk.add_argument("paths", nargs="+", metavar="PATH",
                     help="motion files, folders of them, or clip names as `motion list` shows them")
    chk.add_argument("--json", action="store_true",
                     help="print one JSON list of the per-clip records (instead of the table) "
                          "before the summary line")
    chk.add_argument("--library", default=None, metavar="DIR",
                     help="where to look clip names up (default: the built-in clips)")
    chk.add_argument("--clean-contacts", action="store_true",
                     help="measure each clip after the import's cleaning step, beside the clip "
                          "as imported")
    chk.set_defaults(func=cmd_motion_check)

    ctrl = sub.add_parser("controller", formatter_class=Formatter,
                          help="evaluate or watch the imitation controller",
                          description="The frozen, body-conditioned imitation controller.")
    csub = ctrl.add_subparsers(dest="controller_command", required=True, metavar="ACTION")
    ev = csub.add_parser("eval", formatter_class=Formatter, help="score the controller on clips",
                         description="Roll the controller over whole clips (the body is put back "
                                     "on the reference where it fails, and the clip counts as "
                                     "failed) and print success, MPJPE, MPJPE-g and acceleration "
                                     "error per clip and overall.")
    group = ev.add_mutually_exclusive_group()
    group.add_argument("--clips", nargs="+", metavar="PATH",
                       help="motion files, folders of them, or folders of imported clips")
    group.add_argument("--split", choices=("train", "val", "test"), default="test",
                       help="a split of the library the checkpoint was trained on (val: the "
                            "validation split, where what to ship is chosen; a checkpoint "
                            "trained before it existed gets the library's, with a warning)")
    ev.add_argument("--mirrored", action="store_true", help="with --split: include mirrored copies")
    ev.add_argument("--include-scene", action="store_true",
                    help="with --split: keep its scene clips (default: left out and listed)")
    ev.add_argument("--design", default=None, metavar="FILE", help="design JSON (default: base body)")
    ev.add_argument("--relative-positions", action="store_true",
                    help="position errors and the failure distance in base-body heights, as "
                         "`search` judges a body (default: the checkpoint's setting, metres); "
                         "the same on the base body")
    ev.add_argument("--rfc", default=None, choices=RFC_MODES,
                    help="residual forces (default: the checkpoint's)")
    ev.add_argument("--references", default=None, choices=("imported", "cleaned"),
                    help="the references as imported, or cleaned (`motion import "
                         "--clean-contacts`) (default: as the checkpoint trained on them), to "
                         "judge controllers on the same references")
    ev.add_argument("--checkpoint", default=str(SHIPPED), metavar="FILE")
    ev.add_argument("--jobs", type=int, default=2, help="processes")
    ev.add_argument("--json", action="store_true", help="end with one JSON line of the results")
    ev.set_defaults(func=cmd_controller_eval)
    play = csub.add_parser("play", formatter_class=Formatter, help="render a rollout",
                           description="Render the controller's rollout of CLIP (left) beside "
                                       "the reference (right): an MP4, or a PNG strip.")
    play.add_argument("clip", metavar="CLIP")
    play.add_argument("--out", required=True, metavar="FILE.mp4|FILE.png")
    play.add_argument("--library", default=None, metavar="DIR")
    play.add_argument("--design", default=None, metavar="FILE")
    play.add_argument("--rfc", default=None, choices=RFC_MODES)
    play.add_argument("--checkpoint", default=str(SHIPPED), metavar="FILE")
    play.set_defaults(func=cmd_controller_play)

    search = sub.add_parser(
        "search", formatter_class=Formatter, help="find a body for a clip or a category",
        description="Search the design space (the normalised design vector, from the base "
                    "body: CMA-ES, or the paper's PPO design policy with --method ppo) for the "
                    "body the frozen controller imitates the target clips best with: the "
                    "imitation return summed over them. Writes "
                    "DIR/best_design.json, DIR/humanoid.xml (+ meshes), DIR/history.csv (every "
                    "evaluated design), DIR/result.json (base and found body on the target "
                    "clips and on the checkpoint's test split), DIR/curve.png and "
                    "DIR/bodies.png (PPO: also DIR/ppo_updates.csv); DIR/evaluations.jsonl and "
                    "DIR/cma_state.pkl (ppo_state.pkl) let --resume go on after a kill without "
                    "repeating an evaluation. --method map-elites (quality diversity) keeps the "
                    "best design of each cell of a height x mass grid and writes "
                    "DIR/archive.csv (one row per elite), DIR/archive.png (the grid) and "
                    "DIR/elites.png (the best distinct bodies); its best elite is the found "
                    "body.")
    target_options(search, paths=True)
    search.add_argument("--method", choices=tuple(METHODS), default="cma",
                        help="CMA-ES, PPO on a design policy pi(D | s_0, q_0) (the paper's), or "
                             "MAP-Elites over height x mass (several distinct bodies)")
    elites = search.add_argument_group("map-elites", "settings of --method map-elites only")
    elites.add_argument("--emitter", choices=EMITTERS, default=argparse.SUPPRESS,
                        help="es: CMA-ME (CMA-ES ranked by archive improvement); iso: "
                             "MAP-Elites's iso+line operator (default: es)")
    elites.add_argument("--emitters", type=int, default=argparse.SUPPRESS, metavar="N",
                        help="emitters asked per batch, each --popsize designs (default: 3)")
    elites.add_argument("--cells", type=int, nargs=2, default=argparse.SUPPRESS, metavar=("HEIGHT", "MASS"),
                        help="the archive's cells along height and along mass (default: 10 10)")
    search.add_argument("--budget", type=int, default=DEFAULT_BUDGET, metavar="STEPS",
                        help="simulated control steps (a design on a clip costs its frames - 1)")
    search.add_argument("--seed", type=int, default=0)
    search.add_argument("--out", default="out/search", metavar="DIR")
    search.add_argument("--resume", action="store_true",
                        help="go on with the search saved in DIR")
    search.add_argument("--report", action="store_true",
                        help="also write DIR/report.html (as `evo-design report DIR`) and print "
                             "its path")
    method_options(search, brief=False, test_clips=True)
    compute_options(search)
    search.set_defaults(func=cmd_search)

    dfor = sub.add_parser(
        "design-for", formatter_class=Formatter,
        help="bodies for clips from the design model, without a search",
        description="Ask the amortised design model (trained over the library with the frozen "
                    "controller as the judge) for bodies for the target clips: --samples K "
                    "designs (the mixture's component means first, then draws), each scored on "
                    "the targets by the controller (K evaluations, no training). Writes "
                    "DIR/designs.csv (all K with their scores and body figures), "
                    "DIR/best_design.json, DIR/humanoid.xml (+ meshes), DIR/result.json (base "
                    "and best on the targets and on the test split, the bodies' figures) and "
                    "DIR/bodies.png. `search --init DIR` starts a search from the answer.")
    target_options(dfor, paths=True)
    dfor.add_argument("--model", default=str(DEFAULT_MODEL), metavar="FILE",
                      help="the design model (scripts/train_design_model.py writes one)")
    dfor.add_argument("--samples", type=int, default=16, metavar="K",
                      help="designs taken from the model and scored")
    dfor.add_argument("--seed", type=int, default=0, help="seed of the draws")
    dfor.add_argument("--out", default="out/design_for", metavar="DIR")
    dfor.add_argument("--fix", action="append", default=[], metavar="KEY=VALUE",
                      help="set a design field to VALUE in every design (repeatable)")
    dfor.add_argument("--constrain", action="append", default=[], metavar="PROP=LO:HI",
                      help="bound height_m, mass_kg or bmi to [LO, HI] (repeatable; over the "
                           "model's preset's ranges): each design is projected onto them")
    dfor.add_argument("--objective", choices=tuple(OBJECTIVES), default="episode",
                      help="a clip's score (as search --objective)")
    dfor.add_argument("--test-clips", type=int, default=None, metavar="N",
                      help="evaluate base and best body on only the first N test-split clips "
                           "(unset: all; 0: none)")
    compute_options(dfor)
    dfor.set_defaults(func=cmd_design_for)

    cmp = sub.add_parser(
        "compare", formatter_class=Formatter, help="PPO against CMA-ES at equal budgets",
        description="Run the PPO design policy and CMA-ES on the same target clips with the "
                    "same budget, seeds 0..K-1 each, every (method, seed) in DIR/METHOD_seedK "
                    "(a search folder: --resume goes on after a kill). Prints the table (best "
                    "return, success rate and MPJPE of the best design, wall-clock; mean ± std "
                    "over seeds) and writes DIR/compare.json, DIR/compare.md and "
                    "DIR/compare.png (best return so far vs control steps, mean and min-max "
                    "band over seeds).")
    target_options(cmp, paths=False)
    cmp.add_argument("--budget", type=int, required=True, metavar="STEPS",
                     help="simulated control steps per run")
    cmp.add_argument("--seeds", type=int, default=3, metavar="K", help="seeds 0..K-1 per method")
    cmp.add_argument("--out", default="out/compare", metavar="DIR")
    cmp.add_argument("--resume", action="store_true", help="go on with the runs saved in DIR")
    method_options(cmp, brief=True, test_clips=False)
    compute_options(cmp)
    cmp.set_defaults(func=cmd_compare, clips=None)

    evaluate = sub.add_parser(
        "evaluate", formatter_class=Formatter, help="score a CSV of designs on clips",
        description="Evaluate every design of a CSV (one per row; columns are the KEYs "
                    "`body --set` takes; missing columns and empty cells take the base value) "
                    "on the clips with the frozen controller. A bad row gets its error in the "
                    "output and the rest go on. Rows are read and scored a block at a time "
                    "and each pair's row is appended to --out as it finishes (a killed run "
                    "goes on with --resume); a row's summary line is printed when its clips "
                    "are done. The last stdout line is a JSON object.")
    evaluate.add_argument("designs", metavar="designs.csv")
    evaluate.add_argument("--clips", nargs="+", metavar="NAME|PATH",
                          help="clip names, motion files or folders (default: the checkpoint's "
                               "test split)")
    evaluate.add_argument("--out", default=None, metavar="results.csv",
                          help="one row per (design, clip); bad rows with their error")
    evaluate.add_argument("--resume", action="store_true",
                          help="go on with --out: skip its finished (row, clip) pairs, append "
                               "the rest")
    evaluate.add_argument("--preset", choices=PRESET_NAMES, default=DEFAULT_PRESET,
                          help="the preset each row's outside_preset column is checked "
                               "against: why the body is not a human one (human, the "
                               "default) or free (never outside)")
    evaluate.add_argument("--no-progress", action="store_true", help="no progress bar")
    compute_options(evaluate)
    evaluate.set_defaults(func=cmd_evaluate)

    categories = sub.add_parser(
        "categories", formatter_class=Formatter, help="list categories with their clips",
        description="The categories of the library `search --category` looks in, with their "
                    "clips; the last stdout line is a JSON object {category: [clips]}.")
    categories.add_argument("--library", default=None, metavar="DIR",
                            help="a motion folder (default: the checkpoint's training library)")
    categories.add_argument("--checkpoint", default=str(SHIPPED), metavar="FILE")
    categories.add_argument("--mirrored", action="store_true", help="include mirrored copies")
    categories.set_defaults(func=cmd_categories)

    export = sub.add_parser(
        "export", formatter_class=Formatter, help="a found character as glTF (and BVH)",
        description="Export a search folder's found body (--base: the base body) as a skinned "
                    "glTF 2.0 binary: Anny's mesh shaped by the design (lengths, sizes, height) "
                    "and skinned to the 24-joint skeleton, with the simulated rollout of the "
                    "clip by the frozen controller (the physically valid motion, not the "
                    "reference) as its animation, one keyframe per 30 Hz frame. --bvh writes "
                    "the same motion as BVH on the body's own skeleton (`motion import` reads "
                    "it back). The last stdout line is a JSON object (out, bvh, frames, "
                    "vertices, ...).")
    export.add_argument("dir", metavar="DIR", help="a search folder")
    character_options(export)
    export.add_argument("--out", default=None, metavar="FILE.glb",
                        help="default: DIR/character.glb (DIR/base.glb with --base)")
    export.add_argument("--bvh", default=None, metavar="FILE.bvh", help="also write the motion as BVH")
    export.add_argument("--base", action="store_true", help="export the base body instead")
    export.set_defaults(func=cmd_export)

    report = sub.add_parser(
        "report", formatter_class=Formatter, help="a search's (or compare's) page, offline",
        description="Write DIR/report.html, one self-contained page that works offline: for a "
                    "search folder, the before -> after table with the bodies' plausibility "
                    "figures, the curve, the bodies, a video of base and found body doing the "
                    "clip side by side, and an interactive 3D view of the exported character "
                    "(DIR/character.glb, written too); for a compare folder, the PPO vs CMA-ES "
                    "tables and plot. The 3D viewer is three.js from npm, built by `make web`.")
    report.add_argument("dir", metavar="DIR", help="a search or compare folder")
    character_options(report)
    report.set_defaults(func=cmd_report)
    return parser


