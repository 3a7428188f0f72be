"""``evo-design export`` and ``report`` on a real (short) search folder with the shipped
controller: the glTF passes the Khronos validator and its animation is the simulation, the BVH
reads back to the simulated joints, the page shows the character in a headless Chromium."""
import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pygltflib
import pytest
from scipy.spatial.transform import Rotation

from bodies import Design, build_humanoid
from bodies.skeleton import JOINTS, PARENTS
from cli_runner import run
from controller.checkpoint import SHIPPED, Controller
from controller.motion.clip import Clip
from controller.motion.kinematics import joint_positions
from evo_design.export.motion import simulate, y_up_positions
from evo_design.export.viewer import WEB, viewer_bundle

CLIP = "humanoid3d_dance_a"            # built in, 49 frames


def _tool(condition: bool, reason: str) -> None:
    if not condition:
        pytest.skip(reason)


@pytest.fixture(scope="module")
def search_dir(tmp_path_factory):
    """A finished CMA-ES search (the base body and one generation of 3) on the built-in dance with the
    shipped controller."""
    out = tmp_path_factory.mktemp("search") / "dance"
    proc = run("search", "--clip", CLIP, "--budget", "192", "--popsize", "3", "--test-clips", "0",
               "--out", str(out), "--workers", "1", "--no-progress", "--report")
    # the page is written by `evo-design report` in a process of its own (rendered inside the
    # search's, beside its live worker pool, MuJoCo's EGL render hung in CI runs)
    assert json.loads(proc.stdout.strip().splitlines()[-1])["report"] == str(out / "report.html")
    assert f"report: {out / 'report.html'}" in proc.stdout
    return out


@pytest.fixture(scope="module")
def simulated(search_dir):
    """The found body's simulated motion, computed here as the export computes it."""
    from controller.checkpoint import reference_options
    from evo_design.targets import resolve_clip
    design = Design.load(search_dir / "best_design.json")
    controller = Controller.load(SHIPPED)
    return design, simulate(controller, resolve_clip(CLIP, options=reference_options(controller.info)),
                            design)


@pytest.fixture(scope="module")
def exported(search_dir):
    proc = run("export", str(search_dir), "--bvh", str(search_dir / "character.bvh"))
    return json.loads(proc.stdout.strip().splitlines()[-1])


def _node_world(doc: pygltflib.GLTF2, t: int) -> np.ndarray:
    """(24, 3) the joints' world positions at keyframe t, from the document's rest nodes and
    its animation (glTF's axes)."""
    blob = doc.binary_blob()

    def read(accessor: int, width: int) -> np.ndarray:
        a = doc.accessors[accessor]
        view = doc.bufferViews[a.bufferView]
        data = np.frombuffer(blob, dtype=np.float32, count=a.count * width,
                             offset=view.byteOffset + (a.byteOffset or 0))
        return data.reshape(a.count, width)

    local_r = [Rotation.identity()] * len(JOINTS)
    local_t = [np.array(n.translation) for n in doc.nodes[:len(JOINTS)]]
    anim = doc.animations[0]
    for ch in anim.channels:
        out = anim.samplers[ch.sampler].output
        if ch.target.path == "rotation":
            local_r[ch.target.node] = Rotation.from_quat(read(out, 4)[t].astype(float))
        else:
            local_t[ch.target.node] = read(out, 3)[t].astype(float)
    world_r, world_p = [None] * len(JOINTS), np.zeros((len(JOINTS), 3))
    for i, p in enumerate(PARENTS):
        if p < 0:
            world_r[i], world_p[i] = local_r[i], local_t[i]
        else:
            world_r[i] = world_r[p] * local_r[i]
            world_p[i] = world_p[p] + world_r[p].apply(local_t[i])
    return world_p


def test_the_glb_is_valid_and_its_animation_is_the_simulated_motion(search_dir, exported, simulated):
    design, motion = simulated
    glb = Path(exported["out"])
    assert glb == search_dir / "character.glb" and exported["frames"] == motion.n_frames == 49
    doc = pygltflib.GLTF2().load_binary(str(glb))
    assert len(doc.skins) == 1 and len(doc.skins[0].joints) == 24
    assert [n.name for n in doc.nodes[:24]] == list(JOINTS)
    prim = doc.meshes[0].primitives[0]
    from bodies.anny_mesh import anny_model
    assert doc.accessors[prim.attributes.POSITION].count == exported["vertices"] == \
        anny_model().template_vertices.shape[0]
    assert len(doc.animations) == 1
    anim = doc.animations[0]
    assert len(anim.channels) == 25                              # 24 rotations + the root's path
    assert {doc.accessors[s.input].count for s in anim.samplers} == {motion.n_frames}
    # the skeleton the animation poses is the simulated one (float32 keyframes)
    for t in (0, 17, motion.n_frames - 1):
        np.testing.assert_allclose(_node_world(doc, t), y_up_positions(motion.positions[t]),
                                   atol=2e-5)
    # the mesh stands on the floor at bind, as tall as the body (glTF: +Y up)
    pos = doc.accessors[prim.attributes.POSITION]
    assert pos.min[1] == pytest.approx(0.0, abs=2e-3)
    assert pos.max[1] == pytest.approx(build_humanoid(design).height_m, abs=0.02)


@pytest.mark.parametrize("body", ["found", "base"])
def test_the_khronos_validator_finds_nothing(search_dir, exported, body):
    _tool(shutil.which("node") is not None and (WEB / "node_modules" / "gltf-validator").is_dir(),
          "the glTF validator is not installed (`make web` installs it with npm)")
    if body == "base":
        proc = run("export", str(search_dir), "--base")
        exported = json.loads(proc.stdout.strip().splitlines()[-1])
        assert exported["out"] == str(search_dir / "base.glb") and exported["body"] == "base"
    proc = subprocess.run(["node", str(WEB / "validate_gltf.mjs"), exported["out"]],
                          capture_output=True, text=True, timeout=120, check=True)
    report = json.loads(proc.stdout)
    assert report["issues"]["numErrors"] == 0 and report["issues"]["numWarnings"] == 0, \
        report["issues"]["messages"][:5]
    info = report["info"]
    assert info["hasSkins"] and info["animationCount"] == 1 and info["maxInfluences"] == 4
    assert info["totalVertexCount"] == exported["vertices"]


def test_the_bvh_reads_back_to_the_simulated_joints(search_dir, exported, simulated, tmp_path):
    design, motion = simulated
    body = build_humanoid(design)

    def imported(*flags) -> np.ndarray:
        out = tmp_path / ("clips" + "".join(flags))
        run("motion", "import", exported["bvh"], "--out", str(out), "--no-cache", *flags)
        clip = Clip.load(out / "character.npz")
        assert clip.n_frames == motion.n_frames and clip.fps == motion.fps
        p = joint_positions(clip, body)
        return p - p[:, :1]

    sim = motion.positions - motion.positions[:, :1]
    err = np.linalg.norm(imported("--no-limits") - sim, axis=2)
    assert err.max() < 1e-3                                      # root-relative, metres
    # projected into the joint limits (the default), only the frames move where the simulation
    # passed MuJoCo's soft limits (by degrees: toes and ankles under load)
    m = body.model
    hinges = [j for j in range(m.njnt) if m.jnt_type[j] == 3 and m.jnt_limited[j]]
    q = motion.qpos[:, m.jnt_qposadr[hinges]]
    lo, hi = m.jnt_range[hinges].T
    outside = ((q < lo - 1e-9) | (q > hi + 1e-9)).any(axis=1)
    err = np.linalg.norm(imported() - sim, axis=2).max(axis=1)
    assert (~outside).sum() >= 5 and err[~outside].max() < 1e-3


def test_the_report_page_shows_the_character_in_headless_chromium(search_dir, tmp_path):
    _tool(shutil.which("chromium") is not None, "Debian's chromium is not installed (`make venv` "
          "installs it)")
    try:
        viewer_bundle()
    except Exception as err:  # noqa: BLE001 - ViewerMissing says how to build it
        pytest.skip(str(err))
    from playwright.sync_api import sync_playwright

    page_path = search_dir / "report.html"        # written by the fixture's `search --report`
    text = page_path.read_text()
    import re
    assert not re.search(r"""(src|href)\s*=\s*["']?(https?:)?//""", text)  # nothing from a network
    assert "data:video/mp4;base64," in text and text.count("data:image/png;base64,") == 2
    assert "BMI" in text and "imitation return" in text
    messages, errors = [], []
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=shutil.which("chromium"), args=[
            "--no-sandbox", "--disable-gpu", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
            "--disable-background-networking", "--disable-component-update", "--disable-sync",
            "--no-first-run", "--disable-quic"])
        page = browser.new_page(viewport={"width": 1200, "height": 900})
        page.on("console", lambda m: messages.append((m.type, m.text)))
        page.on("pageerror", lambda e: errors.append(str(e)))
        page.on("requestfailed", lambda r: errors.append(f"request failed: {r.url}"))
        page.goto(page_path.as_uri())
        page.wait_for_function("document.body.dataset.viewer", timeout=90_000)
        state = page.evaluate("({viewer: document.body.dataset.viewer, "
                              "error: document.body.dataset.viewerError, "
                              "pixels: document.body.dataset.characterPixels, "
                              "clip: document.body.dataset.viewerClip})")
        shot = tmp_path / "viewer.png"
        page.locator("#viewer").screenshot(path=str(shot))
        browser.close()
    assert state["viewer"] == "ready", state["error"]
    assert state["clip"] == CLIP and float(state["pixels"]) > 0.005   # the character is drawn
    assert not errors and not [m for m in messages if m[0] == "error"], (errors, messages)
    import imageio.v3 as iio
    image = iio.imread(shot)
    assert image.shape[1] > 600 and image[..., :3].std() > 5           # not a blank canvas


def test_export_and_report_refuse_a_folder_that_is_not_a_search(tmp_path):
    proc = run("export", str(tmp_path), check=False)
    assert proc.returncode == 2 and "no best_design.json" in proc.stderr
    proc = run("report", str(tmp_path / "missing"), check=False)
    assert proc.returncode == 2 and "no such folder" in proc.stderr


def test_blender_imports_the_glb_and_the_bvh(exported):
    blender = shutil.which("blender")
    _tool(blender is not None, "Debian's blender is not installed (`make venv` installs it)")
    script = Path(__file__).with_name("blender_import.py")
    proc = subprocess.run([blender, "-b", "--factory-startup", "--python", str(script), "--",
                           exported["out"], exported["bvh"]], capture_output=True, text=True,
                          timeout=300)
    lines = [l for l in proc.stdout.splitlines() if l.startswith("RESULT ")]
    assert lines, proc.stdout[-2000:] + proc.stderr[-2000:]
    got = json.loads(lines[0][len("RESULT "):])
    assert got["mesh_vertices"] == exported["vertices"]
    assert got["vertex_groups"] == got["bones"] == got["bvh_bones"] == sorted(JOINTS)
    # the glTF's keyframes are timed (seconds, on Blender's own frame rate); the BVH's importer
    # puts one frame on each of Blender's
    seconds = (exported["frames"] - 1) / 30.0
    assert [end - start for start, end in got["gltf_actions"]] == \
        [pytest.approx(seconds * got["fps"], abs=1e-3)]
    start, end = got["bvh_action"]
    assert end - start == exported["frames"] - 1
