"""Shared CMU takes re-exported by Blender onto other pipelines' armatures (``blender_rigs``):
other joint names and trees, twist bones as leaves and inside the chain, rest frames rolled
onto the bones, 60 fps, a bind (T-pose) frame first, and iClone's CC_Base export with all of
them. Each must import to within ``SAME_TAKE_MM`` of the take imported from CMU's own file
(mean root-relative joint position over frames and joints, on the base body, at 30 Hz), at the
take's own speed; a rig whose rest has to be guessed from a motion frame is flagged by
``motion check``. The files are made in the test (one Blender run, a few seconds a take),
never committed."""
import json
import shutil

import pytest

from blender_rigs import VARIANTS, compare, make_rigs, requires_blender, take_of
from cli_runner import run
from controller.motion.formats.bvh import find_joint_map, parse_bvh
from controller.motion.importing import import_clip
from controller.motion.retarget import default_body
from controller.motion.source import MotionFormatError
from shared_data import SHARED_MOTIONS, requires_shared

pytestmark = [requires_blender, requires_shared]

SAME_TAKE_MM = 30.0
"""A re-export imports within this of the original: mean over frames and joints of the
root-relative joint position distance (the issue's bar; two different takes of one dance
differ by 170-210 mm)."""

_BOUND = tuple(v for v in VARIANTS if v.bind_frame)

TAKES = (("02_01", "cmu_bvh/samples/02_01.bvh", None, VARIANTS),
         ("60_01", "cmu_bvh/salsa/60_01_scaled.bvh", (480, 300), VARIANTS),
         ("60_01_start", "cmu_bvh/salsa/60_01_scaled.bvh", (0, 300), _BOUND))
"""(label, file in ``../shared/motions``, the frames cut (start, count) or the whole take, the
re-exports made of it): CMU's walk 02_01 (CMU's 120 Hz BVH, 31 joints, a reference frame
first); salsa 60_01 (the 43-joint Second-Life skeleton, metres, a header that says 120 Hz for a
60 Hz capture) cut to 5 s from 8 s in, where no frame stands (an arm above the shoulder or the
knees bent: ``rest_pose.STANDING_DEG``), so that a rig without its bind frame has no standing
frame to take its rest from; and its first 5 s, where the dance starts at once (joints move
0.2 m a frame), behind the rigs' bind frame."""


def _cut(src, dst, start, frames):
    """The BVH ``src`` with only its frames ``start`` to ``start + frames`` (CMU's own numbers,
    a shorter take)."""
    lines = src.read_text().splitlines()
    k = next(i for i, ln in enumerate(lines) if ln.strip().startswith("Frames:"))
    dst.write_text("\n".join(lines[:k] + [f"Frames: {frames}", lines[k + 1]]
                             + lines[k + 2 + start:k + 2 + start + frames]) + "\n")
    return dst


@pytest.fixture(scope="module")
def rigs(tmp_path_factory):
    folder = tmp_path_factory.mktemp("blender_rigs")
    originals, takes = {}, []
    for label, rel, frames, variants in TAKES:
        src = SHARED_MOTIONS / rel
        if frames is not None:
            (folder / label).mkdir()
            src = _cut(src, folder / label / src.name, *frames)
        clip = import_clip(src)
        originals[label] = clip
        takes.append((take_of(src, clip, label=label), variants))
    files = make_rigs(takes, folder)
    body = default_body()
    out = {}
    for (label, name), written in files.items():
        try:
            clip = import_clip(written.path)
        except MotionFormatError as err:
            out[(label, name)] = (written.path, None, str(err))
            continue
        out[(label, name)] = (written.path, clip, compare(originals[label], clip, body))
    print("\n".join(f"{t} {n}: {r[2]}" for (t, n), r in out.items()))
    return {"originals": originals, "variants": out, "written": files}


_CASES = [(label, v.name) for label, _, _, variants in TAKES for v in variants]


@pytest.mark.parametrize("trial, name", _CASES, ids=[f"{t}-{n}" for t, n in _CASES])
def test_each_re_export_imports_as_the_original(rigs, trial, name):
    """At the take's own speed, a bind frame never played (the same number of 30 Hz frames),
    within ``SAME_TAKE_MM``. Measured (mean / worst joint's mean, mm; walk 02_01, salsa 60_01):
    the Blender round trip, Mixamo's and Unreal's names and trees, HumanIK's and CC_Base's
    rolled rest frames with their bind frame, 0.0 and 1.7 / R_Toe 18.2 (the salsa has no toes);
    Daz's bend/twist pairs 0.0 / L_Hand 0.0 and 1.7 / R_Toe 18.2 (``bvh.fold_chain_helpers``;
    8.8 / R_Wrist 41.7 and 25.5 / R_Hand 108.5 while the twist bone inside the chain was not
    folded into its segment); CC_Base without its bind frame 7.4 / Head 16.5 and 6.2 / R_Toe
    64.1; the salsa's first 5 s behind a bind frame 1.8 / R_Toe 18.6 (8.7 / R_Toe 24.3 with the
    bind frame played, 151 frames for 150, while ``bvh.reference_frame_jump`` kept a frame 0
    followed by the take's own fast first steps, 0.22 and 0.21 m, even when it was the rest). On main
    (b5f0893) every 60 fps walk came out at double speed (43 frames for 86: the CMU table's 120
    fps by the file's name), 104.8-108.2 / R_Toe 329-330, and the salsa without its bind frame
    20.3 / R_Toe 76.4."""
    path, clip, diff = rigs["variants"][(trial, name)]
    assert clip is not None, diff
    original = rigs["originals"][trial]
    assert clip.n_frames == original.n_frames, (
        f"{path.name} ({name}) at {clip.source_fps:g} fps: {clip.n_frames} frames, the original "
        f"{original.n_frames}; {diff}")
    assert diff.mean_mm < SAME_TAKE_MM, f"{trial} {name}: {diff}"


def test_each_rig_maps_its_own_bones(rigs):
    """Every SMPL joint the take has is found on the bone the rig built for it: the hips, knees,
    shoulders and elbows past Daz's bend/twist pairs, Unreal's, HumanIK's and CC_Base's twist and
    share bones never mapped, the CC_Base hip (not its pelvis bone) as the pelvis."""
    for (trial, name), written in rigs["written"].items():
        if not written.smpl:
            continue
        data = parse_bvh(written.path)
        found = find_joint_map(data.joint_names, data.parents)
        assert {k: data.joint_names[j] for k, j in found.items()} == written.smpl, (trial, name)


def test_a_rig_whose_rest_is_guessed_is_flagged_by_motion_check(rigs, tmp_path):
    """A rig that carries its rest (world-aligned rest frames, or a bind frame first) never has
    it guessed. iClone's CC_Base export without its bind frame must build its rest from the
    bones' offsets with the twists, heading and up of a motion frame: from the walk's double
    stance that frame stands, but no frame of the salsa window does, so its rest is a guess:
    the clip's meta says so with how far that frame is from standing, and ``motion check``
    flags it (stderr, the summary's ``rest_guessed``) and not the same take with its bind frame."""
    from controller.motion.library import rest_guessed

    for (trial, name), (_, clip, diff) in rigs["variants"].items():
        variant = next(v for v in VARIANTS if v.name == name)
        assert clip is not None, diff
        if variant.carries_rest:
            assert not rest_guessed(clip), (trial, name, clip.meta.get("rest_pose"))
    bare = next(v.name for v in VARIANTS if not v.carries_rest)
    bound = "iclone_rolled_twist_60fps_bind"
    salsa = rigs["variants"][("60_01", bare)][1]
    rest = salsa.meta["rest_pose"]
    assert rest_guessed(salsa) and rest["frame_stands"] is False and rest["deg_from_standing"] > 0, rest
    folder = tmp_path / "in"
    folder.mkdir()
    shutil.copy(rigs["variants"][("60_01", bare)][0], folder / "60_01_bare.bvh")
    shutil.copy(rigs["variants"][("60_01", bound)][0], folder / "60_01_bound.bvh")
    proc = run("motion", "check", str(folder), "--json", check=False)
    assert proc.returncode == 0, proc.stderr
    records, summary = (json.loads(ln) for ln in proc.stdout.strip().splitlines()[-2:])
    by_name = {r["name"]: r for r in records}
    assert by_name["60_01_bare"]["rest_pose"] == rest
    assert by_name["60_01_bound"]["rest_pose"]["source"] == "t-pose frame"
    assert summary["rest_guessed"] == ["60_01_bare"], summary
    assert "rest pose guessed: 60_01_bare" in proc.stderr and "60_01_bound" not in proc.stderr
