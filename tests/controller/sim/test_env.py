"""The imitation environment: layouts, stable PD against its numpy reference, foot-force
gating, reward terms on known states, termination, and Gymnasium's checker."""
from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from scipy.spatial.transform import Rotation

from bodies import Design, build_humanoid
from controller.motion.clip import CONTROL_FPS
from controller.sim.env import BASE_ACTION_DIM, EnvConfig, ImitationEnv, action_dim
from controller.sim.features import N_HINGES, OBS_DIM, OBS_LAYOUT, obs_slices
from controller.motion.library import MotionLibrary
from controller.sim.pd import PDServos, spd_reference
from controller.sim.reference import heading_frames, heading_yaw, yaw_matrix
from controller.sim.rewards import RewardWeights, get_reward, imitation_reward
from controller.sim.rfc import FOOT_GEOMS, ResidualForces, rfc_action_dim


@pytest.fixture(scope="module")
def library():
    lib, _ = MotionLibrary.load()
    return lib


@pytest.fixture(scope="module")
def walk_env(library):
    return ImitationEnv([library["humanoid3d_walk"], library["humanoid3d_run"]],
                        config=EnvConfig(rfc="foot"))


def test_layouts():
    assert OBS_DIM == sum(n for _, n in OBS_LAYOUT) == 843
    s = obs_slices()
    assert s["design"].stop == OBS_DIM and s["design"].stop - s["design"].start == 121
    assert [action_dim(m) for m in ("none", "root", "foot", "all", "relay")] == [115, 121, 255, 259, 121]
    assert rfc_action_dim("foot") == 4 * 5 * 7
    with pytest.raises(ValueError, match="rfc mode must be one of"):
        EnvConfig(rfc="hands")
    for removed in ("footroot", "contact"):          # removed modes are unknown ones
        with pytest.raises(ValueError, match="rfc mode must be one of"):
            EnvConfig(rfc=removed)


def test_reset_on_reference_gives_known_features(walk_env):
    obs, info = walk_env.reset(seed=3, options={"clip": "humanoid3d_walk", "start": 5})
    assert obs.shape == (OBS_DIM,) and info["frame"] == 5
    s = obs_slices()
    ref = walk_env.ref
    d = walk_env.body.data
    assert obs[s["root_height"]][0] == pytest.approx(d.qpos[2])
    np.testing.assert_allclose(walk_env.xpos, ref.xpos[0], atol=1e-9)   # starts on the reference
    heading = yaw_matrix(heading_yaw(ref.xmat[0, 0]))
    np.testing.assert_allclose(obs[s["ref_pos_diff"]].reshape(24, 3),
                               (ref.xpos[1] - ref.xpos[0]) @ heading, atol=1e-9)
    np.testing.assert_allclose(obs[s["design"]], Design.default().normalized())
    np.testing.assert_allclose(obs[s["ref_hinges"]], ref.qpos[1, walk_env.body.pd.qpos_adr])


def test_heading_frame_removes_yaw_only():
    for yaw in (-2.5, -0.3, 0.0, 1.2, 3.0):
        R = Rotation.from_euler("ZX", [yaw, 0.4]).as_matrix()   # yaw, then pitch about the body x
        assert heading_yaw(R) == pytest.approx(yaw)
        np.testing.assert_allclose(yaw_matrix(yaw), Rotation.from_euler("z", yaw).as_matrix(), atol=1e-12)
        np.testing.assert_allclose(heading_frames(R), yaw_matrix(yaw), atol=1e-12)
        np.testing.assert_allclose(heading_frames(R[None])[0], yaw_matrix(yaw), atol=1e-12)
    up = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])   # facing straight up
    np.testing.assert_array_equal(heading_frames(up), heading_frames(up[None])[0])


def test_wrong_action_shape_is_a_clear_error(walk_env):
    walk_env.reset(seed=0)
    with pytest.raises(ValueError, match=r"action must have shape \(255,\)"):
        walk_env.step(np.zeros(10))


def test_stable_pd_matches_numpy_reference():
    """In the air (no contacts, no limits hit) one MuJoCo substep's velocity change equals
    the servo equation solved in numpy: (M + dt D) qdd = tau - c."""
    h = build_humanoid(Design.default())
    m = h.model
    m.opt.timestep = 1.0 / 180.0
    pd = PDServos(m)
    rng = np.random.default_rng(0)
    kp_s, kd_s = rng.uniform(0.5, 2.0, 23), rng.uniform(0.5, 2.0, 23)
    pd.set_gains(kp_s, kd_s)
    kp, kd = pd.gains(kp_s, kd_s)
    d = mujoco.MjData(m)
    d.qpos[2] += 2.0                                    # 2 m up: nothing touches
    d.qvel[pd.dof_adr] = rng.normal(0, 0.3, 69)
    targets = rng.normal(0, 0.05, 69)
    d.ctrl[:] = targets
    mujoco.mj_forward(m, d)
    assert d.ncon == 0 and not np.any(d.efc_type == mujoco.mjtConstraint.mjCNSTR_LIMIT_JOINT)
    want = spd_reference(m, d, targets, kp, kd, pd.gear)
    v0 = d.qvel.copy()
    mujoco.mj_step(m, d)
    got = (d.qvel - v0) / m.opt.timestep
    np.testing.assert_allclose(got, want, rtol=1e-6, atol=1e-6)


def test_reference_windows_from_the_cached_clip_pose(library):
    """``make_reference`` slices the clip's pose computed once (``clip_pose``); the slow
    reference computes the pose of the window itself, padded by a frame on each side."""
    from dataclasses import replace
    from controller.sim.reference import ClipPose, _reference, fitted_root, make_reference
    h = build_humanoid(Design.default())
    clip = library["humanoid3d_cartwheel"]
    root = fitted_root(clip, h)
    for start, stop in ((0, 40), (17, 60), (50, clip.n_frames), (0, clip.n_frames)):
        got = make_reference(clip, h, start=start, stop=stop, root_pos=root)
        lo, hi = max(start - 1, 0), min(stop + 1, clip.n_frames)
        padded = replace(clip, root_pos=root[lo:hi], rot=clip.rot[lo:hi], meta=dict(clip.meta))
        want = _reference(ClipPose.of(padded), h)
        keep = slice(start - lo, start - lo + stop - start)
        for f in ("qpos", "qvel", "xpos", "xmat", "xvel"):
            np.testing.assert_allclose(getattr(got, f), getattr(want, f)[keep], rtol=0, atol=1e-9,
                                       err_msg=f"{f} {start}:{stop}")


def test_velocity_feedforward_damps_towards_the_reference_velocity():
    """With a target velocity the servo torque is kp (q^ - q) + kv (q^' - q') (kv = kd + kp dt),
    without one kp (q^ - q) - kv q'; checked on MuJoCo's actuator forces, in the air."""
    h = build_humanoid(Design.default())
    m = h.model
    m.opt.timestep = 1.0 / 180.0
    pd = PDServos(m)
    kp, kd = pd.gains()
    kv = kd + kp * m.opt.timestep
    rng = np.random.default_rng(1)
    d = mujoco.MjData(m)
    d.qpos[2] += 2.0
    d.qvel[pd.dof_adr] = rng.normal(0, 0.5, 69)
    q_hat, qd_hat = rng.normal(0, 0.02, 69), rng.normal(0, 0.5, 69)
    q, qd = d.qpos[pd.qpos_adr].copy(), d.qvel[pd.dof_adr].copy()
    for qvel_target, want in ((qd_hat, kp * (q_hat - q) + kv * (qd_hat - qd)),
                              (None, kp * (q_hat - q) - kv * qd)):
        d.ctrl[:] = pd.targets(q_hat, qvel_target)
        mujoco.mj_forward(m, d)
        got = d.actuator_force * pd.gear
        np.testing.assert_allclose(got, np.clip(want, -pd.gear, pd.gear), rtol=1e-9, atol=1e-9)


def test_velocity_feedforward_tracks_a_walk_closer(library):
    """Zero policy action, guide forces on: the walk's mean joint distance to the reference
    (m) falls with the feed-forward (measured 0.08 -> 0.03 m)."""
    dist = {}
    for ff in (False, True):
        env = ImitationEnv([library["humanoid3d_walk"]],
                           config=EnvConfig(rfc="foot", random_start=False, velocity_feedforward=ff))
        env.reset(seed=0, options={"start": 0})
        env.assist = 1.0
        d = []
        for _ in range(env.ref.n_frames - 1):
            _, _, term, _, info = env.step(np.zeros(env.action_dim))
            assert not term
            d.append(info["distance_m"])
        dist[ff] = float(np.mean(d))
    assert dist[True] < 0.045 and dist[False] > 0.06, dist


def test_held_cartwheel_is_not_blocked_by_soft_tissue_contacts(library):
    """The cartwheel held on its reference by the guide forces (zero action, feed-forward on):
    with self-contact between segments two links apart (thigh and belly, collar and neck) the
    body stayed 56 mm MPJPE off; without it, measured 33 mm."""
    from controller.sim.metrics import mpjpe
    clip = library["humanoid3d_cartwheel"]
    env = ImitationEnv([clip], config=EnvConfig(rfc="foot", random_start=False,
                                                window=clip.n_frames, velocity_feedforward=True))
    env.reset(seed=0, options={"start": 0})
    env.assist = 1.0
    pred = [env.xpos.copy()]
    for _ in range(clip.n_frames - 1):
        _, _, term, _, _ = env.step(np.zeros(env.action_dim))
        assert not term
        pred.append(env.xpos.copy())
    assert mpjpe(np.array(pred), env.ref.xpos) < 40.0


def test_stable_pd_holds_a_pose_in_the_air_without_oscillating():
    h = build_humanoid(Design.default())
    m = h.model
    m.opt.gravity[:] = 0.0
    m.opt.timestep = 1.0 / 180.0
    pd = PDServos(m)
    d = mujoco.MjData(m)
    d.qpos[2] += 2.0
    target = np.zeros(69)
    target[list(pd.joint_of_hinge).index(ACT_KNEE)] = 1.0     # bend the left knee 1 rad
    d.ctrl[:] = target
    err = []
    for _ in range(360):
        mujoco.mj_step(m, d)
        err.append(abs(d.qpos[pd.qpos_adr[list(pd.joint_of_hinge).index(ACT_KNEE)]] - 1.0))
    assert err[-1] < 0.05                      # settles near the target within 2 s
    assert max(err[180:]) < 0.05               # and stays there


ACT_KNEE = 3  # index of L_Knee among the 23 actuated joints (SMPL order minus the pelvis)


def test_foot_forces_only_while_the_foot_touches():
    h = build_humanoid(Design.default())
    m = h.model
    rfc = ResidualForces(m, "foot")
    d = mujoco.MjData(m)
    action = np.zeros(rfc.dim).reshape(4, 5, 7)
    action[..., 5] = 1.0        # straight along each geom's +z
    action[..., 6] = 0.1        # 0.1 body weight each
    mujoco.mj_forward(m, d)     # standing in the T-pose: all four foot geoms on the floor?
    touching = rfc.touching(d)
    rfc.set_action(action.ravel(), d, np.eye(3))
    rfc.apply(d)
    for g, name in enumerate(FOOT_GEOMS):
        b = m.body(name).id
        force = np.linalg.norm(d.xfrc_applied[b, :3])
        if touching[g]:
            assert force == pytest.approx(5 * 0.1 * rfc.weight_n)
        else:
            assert force == 0.0
    assert any(touching)
    # a slanted force off the geom's centre: torque about the segment's COM, done by hand
    one = np.zeros((4, 5, 7))
    one[2, 0] = [0.5, -0.3, 0.2, 0.3, 0.1, 1.0, 0.2]
    rfc.set_action(one.ravel(), d, np.eye(3))
    rfc.apply(d)
    g = m.geom(FOOT_GEOMS[2]).id
    R = d.geom_xmat[g].reshape(3, 3)
    p = d.geom_xpos[g] + R @ (rfc.aabb_center[2] + one[2, 0, :3] * rfc.aabb_half[2])
    f = R @ (one[2, 0, 3:6] / np.linalg.norm(one[2, 0, 3:6])) * 0.2 * rfc.weight_n
    b = m.geom_bodyid[g]
    np.testing.assert_allclose(d.xfrc_applied[b, :3], f, atol=1e-9)
    np.testing.assert_allclose(d.xfrc_applied[b, 3:], np.cross(p - d.xipos[b], f), atol=1e-9)
    d.qpos[2] += 0.3            # lift the body: no contact, no force
    mujoco.mj_forward(m, d)
    assert not any(rfc.touching(d))
    rfc.set_action(action.ravel(), d, np.eye(3))
    rfc.apply(d)
    assert np.all(d.xfrc_applied == 0.0)
    assert rfc.magnitudes.sum() == pytest.approx(20 * 0.1)


def test_contact_sensors_gate_like_the_contact_list(library):
    """The foot gating reads the model's floor contact sensors; along a walk and a cartwheel
    they say what a scan of MuJoCo's contact list says, at every substep."""
    seen = set()
    for name in ("humanoid3d_walk", "humanoid3d_cartwheel"):
        env = ImitationEnv([library[name]], config=EnvConfig(rfc="foot", random_start=False))
        env.reset(seed=0, options={"start": 0})
        rfc, m, d = env.body.rfc, env.body.model, env.body.data
        assert rfc._sensor_adr is not None
        for t in range(60):
            for _ in range(env.config.substeps):
                mujoco.mj_step(m, d)
                assert rfc.touching(d) == rfc.touching_from_contacts(d)
                seen.add(rfc.touching(d))
            env.set_state_to_reference(min(t + 1, env.ref.n_frames - 1))
            mujoco.mj_forward(m, d)
            assert rfc.touching(d) == rfc.touching_from_contacts(d)
    assert len(seen) >= 3          # feet on, off and in between were all checked


def test_rfc_all_scales_each_wrench_by_its_segment():
    h = build_humanoid(Design.default())
    m = h.model
    rfc = ResidualForces(m, "all")
    d = mujoco.MjData(m)
    a = np.zeros(rfc.dim).reshape(24, 6)
    a[:, 2] = 1.0
    rfc.set_action(a.ravel(), d, np.eye(3))
    rfc.apply(d)
    up = d.xfrc_applied[h.body_ids, 2]
    np.testing.assert_allclose(up, 3.0 * m.body_mass[h.body_ids] * 9.81, rtol=1e-6)


def test_reward_terms_on_known_states():
    rng = np.random.default_rng(1)
    xmat = Rotation.random(24, random_state=2).as_matrix()
    xpos = rng.normal(size=(24, 3))
    qvel = rng.normal(size=75)
    total, terms = imitation_reward(xmat=xmat, xmat_ref=xmat, qvel=qvel, qvel_ref=qvel, xpos=xpos,
                                    xpos_ref=xpos, residual=np.zeros(20))
    assert terms == pytest.approx({"pose": 1.0, "vel": 1.0, "pos": 1.0, "rfc": 1.0}, abs=1e-12)
    assert total == pytest.approx(1.0)
    turned = xmat.copy()
    turned[4] = xmat[4] @ Rotation.from_rotvec([0.0, 0.3, 0.0]).as_matrix()
    w = RewardWeights()
    total, terms = imitation_reward(xmat=turned, xmat_ref=xmat, qvel=qvel, qvel_ref=qvel + 2.0,
                                    xpos=xpos + 0.1, xpos_ref=xpos, residual=np.full(4, 0.5))
    assert terms["pose"] == pytest.approx(math.exp(-2.0 * 0.09))
    assert terms["vel"] == pytest.approx(math.exp(-0.005 * 75 * 4.0))
    assert terms["pos"] == pytest.approx(math.exp(-5.0 * 24 * 3 * 0.01))
    assert terms["rfc"] == pytest.approx(math.exp(-1.0))
    assert total == pytest.approx(w.w_pose * terms["pose"] + w.w_vel * terms["vel"]
                                  + w.w_pos * terms["pos"] + w.w_rfc * terms["rfc"])
    with pytest.raises(ValueError, match="unknown reward"):
        get_reward("nope")


def test_termination_when_the_body_strays(walk_env):
    walk_env.reset(seed=0, options={"clip": "humanoid3d_walk", "start": 0})
    d = walk_env.body.data
    d.qpos[0] += 1.0                                  # a metre off the reference
    _, _, terminated, truncated, info = walk_env.step(np.zeros(walk_env.action_dim))
    assert terminated and not truncated and info["failed"] and info["distance_m"] > 0.5


def test_divergence_is_reported_not_raised(walk_env):
    walk_env.reset(seed=0, options={"clip": "humanoid3d_walk", "start": 0})
    walk_env.body.data.qvel[:] = 1e12
    _, reward, terminated, _, info = walk_env.step(np.zeros(walk_env.action_dim))
    assert terminated and info["diverged"] and reward == 0.0


def test_window_truncates(library):
    env = ImitationEnv([library["humanoid3d_walk"]], config=EnvConfig(rfc="all", window=5))
    env.reset(seed=0, options={"start": 0})
    big_help = np.zeros(env.action_dim)
    flags = []
    for _ in range(4):
        _, _, term, trunc, _ = env.step(big_help)
        flags.append((term, trunc))
    assert flags[-1] == (False, True) and not any(t for t, _ in flags)
    assert env.ref.n_frames == 5 and env.start == 0


def test_residual_force_reward_sees_magnitudes(library):
    env = ImitationEnv([library["humanoid3d_walk"]], config=EnvConfig(rfc="root"))
    env.reset(seed=0, options={"start": 0})
    a = np.zeros(env.action_dim)
    a[BASE_ACTION_DIM + 2] = 0.5                      # half a body weight up
    _, _, _, _, info = env.step(a)
    assert info["reward_terms"]["rfc"] == pytest.approx(math.exp(-0.25))


def test_guide_forces_hold_the_body_on_the_reference(library):
    """At full strength the training guide forces keep an unactuated-by-policy body on the
    reference through a whole cartwheel; without them it falls within a second."""
    env = ImitationEnv([library["humanoid3d_cartwheel"]], config=EnvConfig(rfc="foot"))
    lengths = {}
    for strength in (0.0, 1.0):
        env.assist = strength
        env.reset(seed=0, options={"start": 0})
        n, done = 0, False
        while not done:
            _, _, term, trunc, info = env.step(np.zeros(env.action_dim))
            n, done = n + 1, term or trunc
        lengths[strength] = (n, term)
    assert lengths[1.0] == (env.ref.n_frames - 1, False)
    assert lengths[0.0][1] and lengths[0.0][0] < 30
    assert info["reward_terms"]["rfc"] == 1.0        # guide forces are not residual forces
    env.assist = 0.0


def test_guide_wrench_is_a_weight_and_spring():
    from controller.sim.assist import guide_wrench
    g = np.array([0.0, 0.0, -9.81])
    x = np.zeros((2, 3))
    w = guide_wrench(strength=0.5, mass=np.array([2.0, 4.0]), xpos=x, xvel=x,
                     xpos_target=np.array([[0.1, 0, 0], [0, 0, 0]]), xvel_target=x,
                     xipos=np.array([[0, 0, -0.1], [0, 0, 0]]), gravity=g)
    np.testing.assert_allclose(w[0, :3], 0.5 * 2.0 * np.array([100 * 0.1, 0, 9.81]))
    np.testing.assert_allclose(w[1, :3], 0.5 * 4.0 * np.array([0, 0, 9.81]))
    np.testing.assert_allclose(w[0, 3:], np.cross([0, 0, 0.1], w[0, :3]))


def test_gymnasium_env_checker(library):
    env = ImitationEnv([library["humanoid3d_walk"]], config=EnvConfig(rfc="foot"))
    check_env(env, skip_render_check=True)
    assert CONTROL_FPS == 30.0


def test_batched_steps_equal_single_steps(library):
    """controller.sim.vec_env.step_all (features and rewards batched) against ImitationEnv.step."""
    from controller.sim.vec_env import step_all
    clips = [library["humanoid3d_walk"], library["humanoid3d_cartwheel"], library["humanoid3d_run"]]
    for mode in ("foot", "all", "relay"):
        single = [ImitationEnv(clips, config=EnvConfig(rfc=mode)) for _ in range(3)]
        batch = [ImitationEnv(clips, config=EnvConfig(rfc=mode)) for _ in range(3)]
        for k, (a, b) in enumerate(zip(single, batch)):
            a.assist = b.assist = 0.5 * k
            oa, _ = a.reset(seed=k)
            ob, _ = b.reset(seed=k)
            np.testing.assert_array_equal(oa, ob)
        rng = np.random.default_rng(0)
        for _ in range(25):
            acts = rng.normal(0.0, 0.3, (3, single[0].action_dim))
            want = [e.step(x) for e, x in zip(single, acts)]
            got = step_all(batch, acts)
            for (o1, r1, t1, u1, i1), (o2, r2, t2, u2, i2) in zip(want, got):
                np.testing.assert_allclose(o2, o1, rtol=1e-12, atol=1e-12)
                assert r2 == pytest.approx(r1, abs=1e-12) and (t1, u1) == (t2, u2)
                assert i2["reward_terms"] == pytest.approx(i1["reward_terms"], abs=1e-12)
            for i, (a, b) in enumerate(zip(single, batch)):
                if want[i][2] or want[i][3]:
                    a.reset(seed=100 + i)
                    b.reset(seed=100 + i)


def test_relative_positions_measure_errors_in_base_body_heights(library):
    """On a body 0.8 x the base height the position term's exponent and the failure distance
    grow by base/height (squared and linear); single and batched steps agree."""
    from controller.sim.env import base_height
    from controller.sim.vec_env import step_all
    small = Design.default().with_values({"height": 0.8})
    clips = [library["humanoid3d_walk"]]
    envs = {rel: ImitationEnv(clips, design=small, config=EnvConfig(rfc="foot", relative_positions=rel))
            for rel in (False, True)}
    batched = ImitationEnv(clips, design=small, config=EnvConfig(rfc="foot", relative_positions=True))
    for e in (*envs.values(), batched):
        e.reset(seed=0, options={"start": 10})
    k = envs[True].body.length_scale
    assert envs[False].body.length_scale == 1.0
    assert k == pytest.approx(base_height() / envs[True].body.humanoid.height_m)
    assert 1.2 < k < 1.3 and 1.8 < base_height() < 1.9
    act = np.zeros(envs[True].action_dim)
    for _ in range(8):
        _, _, _, _, i_abs = envs[False].step(act)
        _, r_rel, _, _, i_rel = envs[True].step(act)
        (_, r_b, _, _, i_b), = step_all([batched], act[None])
        assert i_rel["distance_m"] == pytest.approx(k * i_abs["distance_m"], rel=1e-9)
        assert math.log(i_rel["reward_terms"]["pos"]) == pytest.approx(
            k * k * math.log(i_abs["reward_terms"]["pos"]), rel=1e-9)
        assert i_rel["reward_terms"]["pose"] == pytest.approx(i_abs["reward_terms"]["pose"], rel=1e-12)
        assert r_b == pytest.approx(r_rel, abs=1e-12)
        assert i_b["distance_m"] == pytest.approx(i_rel["distance_m"], abs=1e-12)
    assert i_abs["distance_m"] > 0.01                 # the body has drifted: the test sees errors


def test_failure_is_judged_by_the_mean_joint_distance(library):
    """One joint 0.6 m off the reference leaves the mean joint distance far below the 0.5 m
    that ends an episode: the step does not fail; batched steps agree."""
    from dataclasses import replace
    from controller.sim.vec_env import step_all
    clip = library["humanoid3d_walk"]
    single = ImitationEnv([clip], config=EnvConfig(rfc="none", random_start=False))
    batch = ImitationEnv([clip], config=EnvConfig(rfc="none", random_start=False))
    outs = {}
    for k, e in (("single", single), ("batch", batch)):
        e.reset(options={"start": 3})
        xpos = e.ref.xpos.copy()                       # (the reference may share a cached array)
        xpos[1, 10] += [0.6, 0.0, 0.0]                 # next frame: the reference's joint 10 moved away
        e.ref = replace(e.ref, xpos=xpos)
        outs[k] = e.step(np.zeros(e.action_dim)) if k == "single" else step_all([e], np.zeros((1, e.action_dim)))[0]
    assert outs["single"][4]["distance_m"] < 0.1 and not outs["single"][2]
    assert outs["batch"][4]["distance_m"] == pytest.approx(outs["single"][4]["distance_m"], abs=1e-12)
    assert not outs["batch"][2]


def test_every_registered_reward_takes_the_environments_call():
    """Each entry of ``REWARDS`` called as the environment calls it (single and batched
    states, keyword arguments, the config's weights) gives a finite total and its terms."""
    from controller.sim.rewards import REWARDS
    rng = np.random.default_rng(4)
    xmat = Rotation.random(24, random_state=5).as_matrix()
    single = dict(xmat=xmat, xmat_ref=xmat, qvel=rng.normal(size=75), qvel_ref=rng.normal(size=75),
                  xpos=rng.normal(size=(24, 3)), xpos_ref=rng.normal(size=(24, 3)),
                  residual=rng.uniform(0.0, 0.5, 20), weights=EnvConfig().weights)
    batched = {k: (np.stack([v, v]) if isinstance(v, np.ndarray) else v) for k, v in single.items()}
    assert "imitation" in REWARDS
    for name in REWARDS:
        fn = get_reward(name)
        for kw, shape in ((single, ()), (batched, (2,))):
            total, terms = fn(**kw)
            assert np.shape(total) == shape and np.all(np.isfinite(total)), name
            assert terms and all(np.shape(v) == shape and np.all(np.isfinite(v)) for v in terms.values()), name


def test_relay_moves_the_body_as_the_root_wrench_with_forces_only_on_touching_feet(library):
    """rfc relay: the pelvis wrench passed through the touching foot geoms (their wrench share
    plus the leg motors' ``-J^T w``) gives the same accelerations as RFC-Root's wrench on the
    pelvis, while the only external forces are on feet that touch; in the air it is nothing."""
    clip = library["humanoid3d_walk"]
    wrench = np.array([0.04, -0.03, 0.02, 0.03, -0.05, 0.02])     # body weights, heading frame
    qacc, envs = {}, {}
    for mode in ("root", "relay", "none"):
        env = ImitationEnv([clip], config=EnvConfig(rfc=mode, random_start=False))
        env.reset(options={"start": 6})             # the right heel on the floor
        b, d = env.body, env.body.data
        d.ctrl[:] = d.qpos[b.pd.qpos_adr]            # servo targets where the joints are
        b.rfc.set_action(wrench if mode != "none" else np.zeros(0), d, env.heading)
        b.rfc.apply(d)
        mujoco.mj_forward(b.model, d)
        qacc[mode], envs[mode] = d.qacc.copy(), env
    rfc, d = envs["relay"].body.rfc, envs["relay"].body.data
    touching = np.array(rfc.touching(d))
    assert touching.any() and not touching.all()
    np.testing.assert_allclose(qacc["relay"], qacc["root"], rtol=1e-5, atol=1e-4 * np.abs(qacc["root"]).max())
    assert np.abs(qacc["root"] - qacc["none"]).max() > 1.0     # the wrench does move the body
    others = np.setdiff1d(np.arange(envs["relay"].body.model.nbody), rfc.foot_bodies[touching])
    assert np.all(d.xfrc_applied[others] == 0.0)
    share = d.xfrc_applied[rfc.foot_bodies[touching], :3].sum(axis=0)
    np.testing.assert_allclose(share, envs["relay"].heading @ wrench[:3] * rfc.weight_n, rtol=1e-9)
    np.testing.assert_allclose(rfc.magnitudes, wrench)
    m = envs["relay"].body.model                     # the torques are the servo offsets x kp
    kp = m.actuator_gear[:, 0] * m.actuator_gainprm[:, 0]
    np.testing.assert_allclose(rfc.relay_torques(), (d.ctrl - d.qpos[envs["relay"].body.pd.qpos_adr]) * kp,
                               atol=1e-9)
    d.qpos[2] += 0.3                                 # in the air: no residual, servos untouched
    mujoco.mj_forward(envs["relay"].body.model, d)
    d.ctrl[:] = 0.1
    rfc.set_action(wrench, d, envs["relay"].heading)
    rfc.apply(d)
    assert not any(rfc.touching(d))
    assert np.all(d.xfrc_applied == 0.0) and np.all(d.ctrl == 0.1)


def test_residual_force_is_the_net_external_force_the_step_applied(library):
    """``ResidualForces.force_bw`` after a control step is the magnitude of the net force the
    residual forces put in ``xfrc_applied``, averaged over the substeps, in body weights:
    against the same step played substep by substep with the force read off the data. RFC-Root
    gives its wrench's force; relay its force while a foot touches, nothing in the air."""
    import copy
    clip = library["humanoid3d_walk"]
    rng = np.random.default_rng(0)
    wrench = np.array([0.04, -0.03, 0.02, 0.03, -0.05, 0.02])     # body weights, heading frame
    for mode in ("root", "relay", "foot", "all", "none"):
        env = ImitationEnv([clip], config=EnvConfig(rfc=mode, random_start=False))
        env.reset(options={"start": 6})             # the right heel on the floor
        b, d = env.body, env.body.data
        d.ctrl[:] = d.qpos[b.pd.qpos_adr]
        mujoco.mj_forward(b.model, d)
        action = {"root": wrench, "relay": wrench, "none": np.zeros(0),
                  "foot": rng.uniform(-1.0, 1.0, b.rfc.dim),
                  "all": rng.uniform(-0.1, 0.1, b.rfc.dim)}[mode]
        slow = copy.copy(d)
        b.rfc.set_action(action, d, env.heading)
        b.rfc.step(d, env.config.substeps)
        fast = b.rfc.force_bw
        b.rfc.set_action(action, slow, env.heading)
        forces = []
        for _ in range(env.config.substeps):
            if mode in ("foot", "relay"):
                b.rfc.apply(slow)
            else:
                slow.xfrc_applied[:] = b.rfc._wrench
            forces.append(np.linalg.norm((slow.xfrc_applied[:, :3] - b.rfc.base[:, :3]).sum(axis=0)))
            mujoco.mj_step(b.model, slow)
        assert fast == pytest.approx(np.mean(forces) / b.rfc.weight_n, rel=1e-9, abs=1e-12), mode
        np.testing.assert_array_equal(slow.qpos, d.qpos)
        if mode == "root":
            assert fast == pytest.approx(np.linalg.norm(wrench[:3]), rel=1e-9)
        if mode == "relay":
            assert 0.0 < fast <= np.linalg.norm(wrench[:3]) * (1 + 1e-9)
        if mode == "none":
            assert fast == 0.0
    env = ImitationEnv([clip], config=EnvConfig(rfc="relay", random_start=False))   # in the air
    env.reset(options={"start": 6})
    env.body.data.qpos[2] += 0.5
    mujoco.mj_forward(env.body.model, env.body.data)
    env.body.rfc.set_action(wrench, env.body.data, env.heading)
    env.body.rfc.step(env.body.data, env.config.substeps)
    assert env.body.rfc.force_bw == 0.0


def test_relay_shares_go_through_the_ankle_unless_only_the_toe_is_down():
    from controller.sim.rfc import relay_shares
    np.testing.assert_array_equal(relay_shares((True, True, False, False)), [1, 0, 0, 0])
    np.testing.assert_array_equal(relay_shares((False, True, False, False)), [0, 1, 0, 0])
    np.testing.assert_array_equal(relay_shares((True, True, False, True)), [0.5, 0, 0, 0.5])
    np.testing.assert_array_equal(relay_shares((True, False, True, True)), [0.5, 0, 0.5, 0])
    np.testing.assert_array_equal(relay_shares((False,) * 4), [0, 0, 0, 0])


def test_batched_relay_and_servos_equal_one_body_at_a_time(library):
    """``rfc.relay_wrenches`` and ``pd.set_gains_from_actions`` over three different bodies
    give each body what its own call gives (the batch stacks bodies of different masses,
    gears and segment sizes)."""
    from controller.train.design_distribution import DesignDistribution
    from controller.sim.pd import set_gains_from_actions
    from controller.sim.rfc import relay_wrenches
    rng = np.random.default_rng(3)
    designs = [DesignDistribution(p_base=0.0, p_near=0.0, p_shape=0.0, p_far=1.0).sample(rng) for _ in range(3)]
    pair = [[ImitationEnv([library["humanoid3d_walk"]], design=d, config=EnvConfig(rfc="relay"))
             for d in designs] for _ in range(2)]
    for one, many in zip(*pair):
        one.reset(seed=0, options={"start": 6})
        many.reset(seed=0, options={"start": 6})
    acts = rng.uniform(-1.0, 1.0, (3, action_dim("relay")))
    for e, a in zip(pair[0], acts):
        e.body.pd.set_gains_from_action(a[N_HINGES:BASE_ACTION_DIM])
        e.body.rfc.set_relay(a[BASE_ACTION_DIM:], e.body.data, e.heading)
    kv = set_gains_from_actions([e.body.pd for e in pair[1]], acts[:, N_HINGES:BASE_ACTION_DIM])
    relay_wrenches([e.body.rfc for e in pair[1]], acts[:, BASE_ACTION_DIM:],
                   [e.body.data for e in pair[1]], np.stack([e.heading for e in pair[1]]))
    masses = {round(float(e.body.model.body_mass.sum()), 3) for e in pair[0]}
    assert len(masses) == 3
    for k, (one, many) in enumerate(zip(*pair)):
        m1, m2 = one.body.model, many.body.model
        np.testing.assert_allclose(m2.actuator_gainprm[:, 0], m1.actuator_gainprm[:, 0], rtol=1e-12)
        np.testing.assert_allclose(m2.actuator_biasprm[:, 1:3], m1.actuator_biasprm[:, 1:3], rtol=1e-12)
        np.testing.assert_allclose(kv[k], one.body.pd.kv_over_kp, rtol=1e-12)
        np.testing.assert_allclose(many.body.rfc.relay_torques((True,) * 4),
                                   one.body.rfc.relay_torques((True,) * 4), rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(many.body.rfc.magnitudes, acts[k, BASE_ACTION_DIM:])
        assert np.abs(one.body.rfc.relay_torques((True,) * 4)).max() > 1.0   # the wrench is real


def test_takeoff_starts_begin_shortly_before_a_takeoff(library):
    """The backflip leaves the floor once (frame 20: the reference crouches, then flies), the
    run at each stride's flight, the walk never. With ``takeoff_start`` 1 every episode of the
    backflip starts at most ``takeoff_lead`` frames before it; the walk, having none, starts
    anywhere; at 0 the starts are the uniform ones of before, draw for draw."""
    from controller.sim.phases import takeoff_frames
    flip, walk, run = (library[n] for n in ("humanoid3d_backflip", "humanoid3d_walk", "humanoid3d_run"))
    assert takeoff_frames(flip).tolist() == [20] and takeoff_frames(walk).size == 0
    assert takeoff_frames(run).size >= 2
    starts = {}
    for p in (0.0, 1.0):
        config = EnvConfig(rfc="none", takeoff_start=p, takeoff_lead=6, window=8)
        env = ImitationEnv([flip, walk], config=config)
        env.reset(seed=3)
        starts[p] = []
        for _ in range(60):
            env.reset()
            starts[p].append((env.ref.name, env.start))
    flips = [s for name, s in starts[1.0] if name == "humanoid3d_backflip"]
    assert flips and all(14 <= s <= 20 for s in flips) and len(set(flips)) > 3
    walks = [s for name, s in starts[1.0] if name == "humanoid3d_walk"]
    assert walks and max(walks) - min(walks) > 10
    from gymnasium.utils.seeding import np_random
    rng, _ = np_random(3)                 # the uniform draws: a clip, then a frame, per reset
    uniform = []
    for _ in range(61):
        c = (flip, walk)[int(rng.integers(2))]
        uniform.append((c.name, int(rng.integers(c.n_frames - 1))))
    assert starts[0.0] == uniform[1:]
    with pytest.raises(ValueError, match="takeoff_start must be a probability"):
        EnvConfig(takeoff_start=1.5)
