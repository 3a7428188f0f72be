"""The default humanoid and the physical effect of every design field, in numbers."""
import mujoco
import numpy as np
import pytest

from bodies import JOINTS, PARENTS, Design, build_humanoid
from bodies.anny_mesh import anny_mesh_height
from bodies.humanoid import NO_EXCLUDE
from bodies.skeleton import ACTUATED_JOINTS, HINGE_ORDER, JOINT_LIMITS_DEG, hinge_names
from physics_checks import hold_with_pd


@pytest.fixture(scope="module")
def base():
    return build_humanoid(Design.default())


def _bone_lengths(h):
    return np.array([np.linalg.norm(h.model.body(n).pos) for n in JOINTS[1:]])


def test_default_body_structure(base):
    m = base.model
    assert m.nbody == 25 and m.nu == 69 and m.njnt == 70 and m.ngeom == 25
    assert [m.body(i).name for i in base.body_ids] == list(JOINTS)
    for i, name in enumerate(JOINTS[1:], start=1):
        assert m.body(name).parentid[0] == m.body(JOINTS[PARENTS[i]]).id
    assert m.jnt_type[0] == mujoco.mjtJoint.mjJNT_FREE
    hinges = m.jnt_type[1:]
    assert np.all(hinges == mujoco.mjtJoint.mjJNT_HINGE) and np.all(m.jnt_limited[1:])
    assert np.all(m.body_quat[1:] == [1, 0, 0, 0])  # every body frame aligned with the world
    assert np.all(m.dof_armature[6:] >= 0.1) and np.all(m.dof_damping[6:] > 0)
    assert sorted(m.actuator(i).name for i in range(m.nu)) == sorted(
        h for j in ACTUATED_JOINTS for h in hinge_names(j))


def test_default_body_is_an_adult_of_real_weight_and_anny_height(base):
    assert 55.0 <= base.mass_kg <= 95.0
    anny_h = anny_mesh_height(Design.default().group("beta"))
    assert abs(base.height_m - anny_h) / anny_h < 0.02
    assert 1.5 < base.height_m < 2.0


def test_men_are_taller_and_heavier_than_women():
    male = build_humanoid(Design({"beta.gender": 0.0}))
    female = build_humanoid(Design({"beta.gender": 1.0}))
    assert male.height_m - female.height_m > 0.05
    assert male.mass_kg - female.mass_kg > 10.0
    assert 75 < male.mass_kg < 105 and 55 < female.mass_kg < 85


def test_t_pose_arms_horizontal_and_legs_down(base):
    g = base.geometry
    j = {n: g.joints[i] for i, n in enumerate(JOINTS)}
    for s, sign in (("L", 1), ("R", -1)):
        chain = [j[f"{s}_{n}"] for n in ("Shoulder", "Elbow", "Wrist", "Hand")]
        assert np.ptp([p[2] for p in chain]) < 1e-9 and np.ptp([p[1] for p in chain]) < 1e-9
        assert np.all(np.diff([sign * p[0] for p in chain]) > 0.05)
        assert j[f"{s}_Hip"][2] > j[f"{s}_Knee"][2] > j[f"{s}_Ankle"][2] > j[f"{s}_Toe"][2] > 0
    assert j["Head"][2] > j["Neck"][2] > j["Spine3"][2] > j["Spine2"][2] > j["Spine1"][2] > j["Pelvis"][2]
    assert j["L_Toe"][1] < j["L_Ankle"][1] - 0.08  # the feet point forward, along -Y


def test_soles_are_flat_and_on_the_floor(base):
    g = base.geometry
    assert min(p[:, 2].min() for p in g.points) == 0.0
    for side in "LR":
        sole = np.concatenate([g.points[JOINTS.index(f"{side}_{s}")] for s in ("Ankle", "Toe")])
        on_floor = sole[sole[:, 2] < 1e-9]
        assert np.ptp(on_floor[:, 1]) > 0.15, "heel to toe rests on the floor plane"
        assert np.ptp(on_floor[:, 0]) > 0.05


def test_knee_flexion_moves_the_ankle_back(base):
    m = base.model
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)
    ankle0 = d.xpos[m.body("L_Ankle").id].copy()
    d.qpos[m.jnt_qposadr[m.joint("L_Knee_x").id]] = 0.5
    mujoco.mj_kinematics(m, d)
    moved = d.xpos[m.body("L_Ankle").id] - ankle0
    assert moved[1] > 0.1  # +Y is behind a body that faces -Y
    lo, hi = m.jnt_range[m.joint("L_Knee_x").id]
    assert lo == pytest.approx(np.deg2rad(-5.0)) and hi > 2.0  # one way, past 5 deg of hyperextension
    assert m.jnt_range[m.joint("L_Elbow_z").id][1] == 0.0 and m.jnt_range[m.joint("R_Elbow_z").id][0] == 0.0


def test_hinge_orders_keep_gimbal_lock_outside_the_joint_range():
    """Three hinges lock when the middle angle reaches +-90 deg: every joint but the shoulders
    has a middle hinge whose range stays clear of it."""
    for joint, order in HINGE_ORDER.items():
        assert sorted(order) == ["x", "y", "z"]
        lo, hi = JOINT_LIMITS_DEG[joint][order[1]]
        if joint.endswith("_Shoulder"):
            assert order[2] == "x"  # the arm's twist last: locked only pointing forward or back
        else:
            assert -80 <= lo and hi <= 80, joint


def test_excludes_are_tree_neighbours_and_the_pairs_overlapping_at_rest(base):
    """Self-contact is off between segments two links apart (a thigh and the lower spine, the
    collars and the neck) and between pairs that overlap at rest; on everywhere else (a hand
    still hits its thigh, a forearm the belly)."""
    from bodies.humanoid import rest_overlaps, tree_neighbours
    from bodies.mjcf import humanoid_xml
    m = base.model
    for side in "LR":  # the armpit: at rest in the T-pose, and with the arms down
        assert ("Spine3", f"{side}_Shoulder") in base.excludes
        assert ("Spine2", f"{side}_Shoulder") in base.excludes
        assert (f"{side}_Hip", "Spine1") in base.excludes          # siblings under the pelvis
        assert ("Neck", f"{side}_Collar") in base.excludes         # siblings under Spine3
        assert (f"{side}_Hip", f"{side}_Wrist") not in base.excludes
        assert (f"{side}_Elbow", "Spine1") not in base.excludes
    assert ("L_Hip", "R_Hip") in base.excludes
    probe = mujoco.MjModel.from_xml_string(humanoid_xml(base.design, base.geometry), base.assets)
    assert set(base.excludes) == set(tree_neighbours()) | set(rest_overlaps(probe))
    assert len(tree_neighbours()) == 26
    active = m.exclude_signature[m.exclude_signature != NO_EXCLUDE]
    assert len(active) == len(base.excludes)
    assert ({frozenset((m.body(int(s) >> 16).name, m.body(int(s) & 0xFFFF).name)) for s in active}
            == {frozenset(p) for p in base.excludes})
    assert np.all(m.geom_contype == 1) and np.all(m.geom_conaffinity == 1)
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    floor = m.geom("floor").id
    assert all(c.dist >= 0 for c in d.contact[: d.ncon] if floor not in (c.geom1, c.geom2))
    assert all(c.dist > -1e-6 for c in d.contact[: d.ncon])  # soles on z = 0 (float32 meshes)
    # non-adjacent segments do collide: press the left arm down into the thigh
    d.qpos[m.jnt_qposadr[m.joint("L_Shoulder_y").id]] = 1.75
    mujoco.mj_forward(m, d)
    bodies = {frozenset((m.body(m.geom_bodyid[c.geom1]).name, m.body(m.geom_bodyid[c.geom2]).name))
              for c in d.contact[: d.ncon]}
    assert frozenset(("L_Hip", "L_Wrist")) in bodies


def test_weight_scales_total_mass(base):
    h = build_humanoid(Design({"weight": 1.2}))
    assert h.mass_kg / base.mass_kg == pytest.approx(1.2, rel=0.01)
    assert h.height_m == pytest.approx(base.height_m, rel=1e-9)


def test_height_scales_stature_and_every_segment(base):
    h = build_humanoid(Design({"height": 1.1}))
    assert h.height_m / base.height_m == pytest.approx(1.1, rel=0.01)
    np.testing.assert_allclose(_bone_lengths(h) / _bone_lengths(base), 1.1, rtol=1e-6)
    assert h.mass_kg / base.mass_kg == pytest.approx(1.1 ** 3, rel=1e-6)


def test_density_doubles_one_segment_mass(base):
    h = build_humanoid(Design({"density.L_Hand": 2000.0}))
    assert h.model.body("L_Hand").mass[0] / base.model.body("L_Hand").mass[0] == pytest.approx(2.0, rel=1e-6)
    assert h.model.body("R_Hand").mass[0] == pytest.approx(base.model.body("R_Hand").mass[0], rel=1e-9)


def test_gear_and_friction(base):
    h = build_humanoid(Design({"gear.all": 2.0, "friction.all": 7.5}))
    np.testing.assert_allclose(h.model.actuator_gear[:, 0], 2.0 * base.model.actuator_gear[:, 0])
    assert np.all(h.model.dof_frictionloss[6:] == 7.5) and np.all(base.model.dof_frictionloss == 0)
    k = Design({"gear.L_Knee": 3.0, "friction.Neck": 2.0})
    hk = build_humanoid(k)
    for name in hinge_names("L_Knee"):
        assert hk.model.actuator(name).gear[0] == pytest.approx(3.0 * base.model.actuator(name).gear[0])
    assert hk.model.actuator("R_Knee_x").gear[0] == base.model.actuator("R_Knee_x").gear[0]
    for name in hinge_names("Neck"):
        assert hk.model.dof_frictionloss[hk.model.joint(name).dofadr[0]] == 2.0


def test_length_stretches_the_shin(base):
    h = build_humanoid(Design({"length.L_Knee": 1.2}))
    shin = np.linalg.norm(h.model.body("L_Ankle").pos) / np.linalg.norm(base.model.body("L_Ankle").pos)
    assert shin == pytest.approx(1.2, rel=1e-6)
    thigh = np.linalg.norm(h.model.body("L_Knee").pos) / np.linalg.norm(base.model.body("L_Knee").pos)
    assert thigh == pytest.approx(1.0, rel=1e-9)
    knee = JOINTS.index("L_Knee")
    z_extent = lambda g: np.ptp(g.points[knee][:, 2])
    assert z_extent(h.geometry) / z_extent(base.geometry) == pytest.approx(1.2, rel=0.03)


def test_size_thickens_across_the_bone_only(base):
    h = build_humanoid(Design({"size.L_Elbow": 2.0}))
    i = JOINTS.index("L_Elbow")
    old, new = base.geometry.points[i], h.geometry.points[i]
    assert np.ptp(new[:, 0]) == pytest.approx(np.ptp(old[:, 0]), rel=1e-6)  # along the forearm
    assert np.ptp(new[:, 2]) == pytest.approx(2 * np.ptp(old[:, 2]), rel=1e-6)
    assert h.model.body("L_Elbow").mass[0] / base.model.body("L_Elbow").mass[0] == pytest.approx(4.0, rel=1e-6)
    np.testing.assert_allclose(h.geometry.joints, base.geometry.joints)


def test_base_bodies_stand_under_pd():
    for design in (Design.default(), Design({"beta.gender": 0.0}), Design({"beta.gender": 1.0})):
        r = hold_with_pd(build_humanoid(design), lift_m=0.0, seconds=2.0)
        assert r.finite and not r.warnings
        assert r.pelvis_end_m > r.pelvis_start_m - 0.02, design


def _falling(m: mujoco.MjModel, seconds: float) -> np.ndarray:
    """qpos over ``seconds`` of the body dropped from 5 cm with a knee bent and the arms let
    fall onto the thighs, no control: floor contact and self-contact."""
    d = mujoco.MjData(m)
    d.qpos[2] += 0.05
    d.qpos[m.jnt_qposadr[m.joint("L_Knee_x").id]] = 0.8
    out = []
    for _ in range(int(round(seconds / m.opt.timestep))):
        mujoco.mj_step(m, d)
        out.append(d.qpos.copy())
    return np.array(out)


@pytest.mark.parametrize("seed", [None, 3])
def test_built_model_is_the_exported_one(tmp_path, seed):
    """The build gives MuJoCo each segment's points and writes its excluded pairs into
    precompiled slots; the export writes the points as OBJ meshes and lists the pairs. The
    two models are the same, bitwise: hulls, masses, inertias and a second of motion."""
    design = Design.default() if seed is None else Design.random(np.random.default_rng(seed))
    built = build_humanoid(design)
    m = mujoco.MjModel.from_xml_path(str(built.export(tmp_path / "body")))
    b = built.model
    for name in ("body_mass", "body_inertia", "body_ipos", "body_pos", "mesh_vert", "mesh_graph",
                 "geom_rbound", "dof_frictionloss", "actuator_gear"):
        assert np.array_equal(getattr(b, name), getattr(m, name)), name
    assert sorted(b.exclude_signature[: m.nexclude]) == sorted(m.exclude_signature)
    assert np.all(b.exclude_signature[m.nexclude:] == NO_EXCLUDE)
    assert np.array_equal(_falling(b, 1.0), _falling(m, 1.0))


def test_export_loads_from_path(tmp_path, base):
    path = base.export(tmp_path / "body")
    m = mujoco.MjModel.from_xml_path(str(path))
    assert m.nbody == 25 and m.nu == 69
    assert m.body_mass.sum() == pytest.approx(base.mass_kg, rel=1e-6)
    assert sorted(p.name for p in (tmp_path / "body").glob("*.obj")) == sorted(f"{n}.obj" for n in JOINTS)
    assert Design.load(tmp_path / "body" / "design.json") == base.design


def test_hull_points_are_the_segments_hull_vertices():
    """``Humanoid.hull_points`` (read off MuJoCo's hull graph) are exactly the points Qhull
    (SciPy) makes the vertices of each segment's hull, and the lowest of them is the lowest
    point of the segment."""
    from scipy.spatial import ConvexHull
    h = build_humanoid(Design.random(np.random.default_rng(5)))
    for i, points in enumerate(h.geometry.points):
        want = points[np.sort(ConvexHull(points).vertices)]
        assert np.array_equal(h.hull_points[i], want), JOINTS[i]
        assert h.hull_points[i][:, 2].min() == points[:, 2].min()
