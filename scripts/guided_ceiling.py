"""What the body can follow at best: every clip held on its reference by the training guide
forces (``controller.sim.assist`` at full strength), the policy's action zero, the servos tracking
the reference (velocity feed-forward on).

No policy balances better than the guide forces hold, so a clip that this run cannot track
(a limb that stays tens of degrees off, MPJPE far above the bar) is a clip no controller will
imitate on this body: a retargeting, joint-limit or self-collision problem, not a learning one.
Prints per split (train, test, scene: ``controller.motion.scene``), source and category the
mean and median MPJPE / MPJPE-g (mm, mean joint distance, metres of the base body) and how many
clips are within 30 mm; ``--jsonl`` writes one line per clip with the body with the largest
world orientation error. ``--clean-contacts`` holds the body on the references as the import's
cleaning step leaves them (``ImportOptions.clean_contacts``).

    python scripts/guided_ceiling.py [--jobs 2] [--jsonl out/guided_ceiling.jsonl] [--limit N] [--clean-contacts] [MOTIONS ...]
"""
from __future__ import annotations

import argparse
import json
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bodies import Design  # noqa: E402
from bodies.skeleton import JOINTS  # noqa: E402
from controller.motion.clip import Clip  # noqa: E402
from controller.motion.importing import ImportOptions  # noqa: E402
from controller.sim.env import EnvConfig, ImitationEnv  # noqa: E402
from controller.motion.library import MotionLibrary, default_motion_paths  # noqa: E402
from controller.sim.metrics import imitation_metrics  # noqa: E402
from controller.sim.rewards import rotation_angles  # noqa: E402


def source_of(clip: Clip) -> str:
    """The collection a clip comes from, by its file's folder."""
    parts = Path(clip.source).parts
    for name in ("deepmimic", "cmu_bvh", "cmu_amc", "hdm05"):
        if name in parts:
            return name
    return "built-in" if "pybullet_data" in clip.source else "other"


def guided(clip: Clip) -> dict:
    """Zero action, guide forces at full strength, the whole clip from its first frame."""
    env = ImitationEnv([clip], design=Design.default(),
                       config=EnvConfig(rfc="foot", random_start=False, window=max(clip.n_frames, 2),
                                        velocity_feedforward=True))
    env.reset(options={"start": 0})
    env.assist = 1.0
    T = env.ref.n_frames
    pred = np.zeros((T, 24, 3))
    pred[0] = env.xpos
    angle = np.zeros(24)
    fell = False
    for t in range(1, T):
        _, _, failed, _, _ = env.step(np.zeros(env.action_dim))
        pred[t] = env.xpos
        angle += np.degrees(rotation_angles(env.xmat, env.ref.xmat[t]))
        if failed:
            fell = True
            env.set_state_to_reference(t)
            env.assist = 1.0
    angle /= max(T - 1, 1)
    m = imitation_metrics(pred, env.ref.xpos, fell=fell)
    worst = int(np.argmax(angle))
    return {"clip": clip.name, "category": clip.category, "source": source_of(clip),
            "frames": T, "fell": fell, "mpjpe": m["mpjpe"], "mpjpe_g": m["mpjpe_g"],
            "mean_angle_deg": float(angle.mean()), "worst_body": JOINTS[worst],
            "worst_angle_deg": float(angle[worst])}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--jsonl", default=None)
    p.add_argument("--limit", type=int, default=None, help="only the first N clips")
    p.add_argument("--clean-contacts", action="store_true",
                   help="the references as cleaning leaves them (motion import --clean-contacts)")
    p.add_argument("motions", nargs="*", help="motion files or folders (default: the training library)")
    args = p.parse_args()
    lib, _ = MotionLibrary.load(args.motions or default_motion_paths(), jobs=args.jobs,
                                options=ImportOptions(clean_contacts=args.clean_contacts))
    clips = [lib[n] for n in sorted(lib.clips)][: args.limit]
    import joblib
    rows = joblib.Parallel(n_jobs=args.jobs)(joblib.delayed(guided)(c) for c in clips)
    for r in rows:
        r["split"] = lib.split[r["clip"]]
    if args.jsonl:
        Path(args.jsonl).parent.mkdir(parents=True, exist_ok=True)
        Path(args.jsonl).write_text("".join(json.dumps(r) + "\n" for r in rows))
    groups: dict[str, list[dict]] = defaultdict(list)
    for r in rows:
        groups[f"split {r['split']}"].append(r)
        groups[f"source {r['source']}"].append(r)
        groups[f"category {r['category']}"].append(r)
    groups["all"] = rows
    print(f"{'group':28s} {'clips':>5s} {'fell':>4s} {'MPJPE mean':>10s} {'MPJPE med':>9s} "
          f"{'MPJPE-g mean':>12s} {'MPJPE-g med':>11s} {'<=30mm':>6s}")
    for name in sorted(groups, key=lambda k: (k != "all", not k.startswith("split"), k)):
        g = groups[name]
        mp, mg = np.array([r["mpjpe"] for r in g]), np.array([r["mpjpe_g"] for r in g])
        print(f"{name:28s} {len(g):5d} {sum(r['fell'] for r in g):4d} {mp.mean():10.1f} "
              f"{np.median(mp):9.1f} {mg.mean():12.1f} {np.median(mg):11.1f} {int((mp <= 30).sum()):6d}")
    worst = sorted(rows, key=lambda r: -r["mpjpe"])[:10]
    print("largest MPJPE even when held:", ", ".join(
        f"{r['clip']} {r['mpjpe']:.0f} mm ({r['worst_body']} {r['worst_angle_deg']:.0f} deg)" for r in worst))


if __name__ == "__main__":
    main()
