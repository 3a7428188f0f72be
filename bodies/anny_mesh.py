"""Anny's skinned mesh, cut into the 24 SMPL segments and posed into a T-pose.

Anny (Apache-2.0 code, CC0 MakeHuman assets) plays the role SMPL plays in the paper: its
phenotype parameters are the shape beta. Each vertex goes to the segment of largest summed
skinning weight (the paper's rule); the arm chains are then turned rigidly, joint by joint, from
Anny's A-pose into SMPL's T-pose (arms along +-X, palms down); the soles are flattened.
"""
from __future__ import annotations

import contextlib
import functools
import os
import sys
import time
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from bodies.skeleton import ANNY_BONES, ARM_CHAINS, JOINT_ANCHORS, JOINTS

PHENOTYPES: tuple[str, ...] = ("gender", "age", "muscle", "weight", "height", "proportions")
"""Anny's phenotype parameters, each in [0, 1]: gender 0 male .. 1 female; age -1/3 newborn,
0 baby, 1/3 child, 2/3 young adult, 1 old; the rest from minimum to maximum."""

SOLE_BAND_M = 0.012
"""Foot and toe vertices within this height of the lowest one are pressed onto the sole plane."""


@dataclass(frozen=True)
class SegmentedBody:
    """A rest body in the T-pose, world frame (+Z up, faces -Y), sole at z = 0, metres.

    points[i]: (n_i, 3) vertices of segment JOINTS[i]; joints: (24, 3) joint positions;
    mesh_height: top of the head minus the sole, of the whole posed mesh.
    """

    points: tuple[np.ndarray, ...]
    joints: np.ndarray
    mesh_height: float


def _anny_cache_dir() -> str:
    return os.environ.get("ANNY_CACHE_DIR", os.path.join(os.path.expanduser("~"), ".cache", "anny"))


def _cache_is_built() -> bool:
    root = _anny_cache_dir()
    for _dirpath, _dirs, files in os.walk(root):
        if any(f.startswith("build_compact_model_data") for f in files):
            return True
    return False


@contextlib.contextmanager
def _quiet_stdout():
    """Anny's GPU-kernel library (warp) prints a start-up banner on stdout when imported, and a
    CUDA notice on a machine without a GPU; keep stdout for results."""
    sys.stdout.flush()
    saved = os.dup(1)
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        yield
    finally:
        sys.stdout.flush()
        os.dup2(saved, 1)
        os.close(saved)
        os.close(devnull)


@functools.lru_cache(maxsize=1)
def anny_model():
    """The Anny model, loaded once per process (the first use ever builds its cache)."""
    if not _cache_is_built():
        print(
            f"Building Anny's body-model cache in {_anny_cache_dir()} (first use only: about "
            "50 s and 800 MB; set ANNY_CACHE_DIR to put it elsewhere) ...",
            file=sys.stderr, flush=True,
        )
    start = time.perf_counter()
    with _quiet_stdout():
        import anny
        import torch

        torch.set_num_threads(1)
        model = anny.Anny()
    if time.perf_counter() - start > 5.0:
        print(f"Anny ready after {time.perf_counter() - start:.0f} s.", file=sys.stderr, flush=True)
    return model


@functools.lru_cache(maxsize=1)
def _segment_of_vertex() -> np.ndarray:
    """(V,) segment index of each template vertex: the largest summed skinning weight."""
    model = anny_model()
    labels = list(model.bone_labels)
    bone_to_segment = np.full(len(labels), -1)
    for seg, bones in enumerate(ANNY_BONES[j] for j in JOINTS):
        for bone in bones:
            bone_to_segment[labels.index(bone)] = seg
    missing = [labels[i] for i in np.flatnonzero(bone_to_segment < 0)]
    if missing:
        raise RuntimeError(f"Anny bones not assigned to any segment: {missing}")
    weights = model.vertex_bone_weights.detach().cpu().numpy()
    seg_idx = bone_to_segment[model.vertex_bone_indices.detach().cpu().numpy()]
    summed = np.zeros((weights.shape[0], len(JOINTS)))
    np.add.at(summed, (np.arange(weights.shape[0])[:, None], seg_idx), weights)
    return summed.argmax(axis=1)


def _rest_mesh(phenotype: dict[str, float]) -> tuple[np.ndarray, np.ndarray]:
    """Anny's rest (A-pose) vertices (V, 3) and bone heads (104, 3) for ``phenotype``."""
    import torch

    model = anny_model()
    values = torch.tensor([[float(phenotype[k]) for k in model.phenotype_labels]], dtype=model.dtype)
    with torch.no_grad():
        coeffs = model._get_phenotype_blendshape_coefficients(
            values, torch.zeros((1, 0), dtype=model.dtype), torch.zeros((1, 0), dtype=model.dtype)
        )
        rest = model.get_rest_model(coeffs)
    return (rest["rest_vertices"][0].cpu().numpy().astype(np.float64),
            rest["rest_bone_heads"][0].cpu().numpy().astype(np.float64))


def _align(v: np.ndarray, target: np.ndarray) -> Rotation:
    """The smallest rotation taking direction v onto direction target."""
    rot, _ = Rotation.align_vectors(target[None], v[None])
    return rot


def _turn(points: list[np.ndarray], joints: np.ndarray, segments: list[int], pivot: np.ndarray,
          rot: Rotation) -> None:
    """Rotate the given segments' points and joints rigidly about ``pivot`` (in place)."""
    for seg in segments:
        points[seg] = rot.apply(points[seg] - pivot) + pivot
        joints[seg] = rot.apply(joints[seg] - pivot) + pivot


def _t_pose_arms(points: list[np.ndarray], joints: np.ndarray) -> None:
    """Turn each arm, joint by joint, so upper arm, forearm and hand lie along +-X (in place)."""
    index = {name: i for i, name in enumerate(JOINTS)}
    for side, chain in ARM_CHAINS.items():
        target = np.array([1.0 if side == "L" else -1.0, 0.0, 0.0])
        ids = [index[n] for n in chain]
        for k in range(len(ids) - 1):
            pivot = joints[ids[k]].copy()
            _turn(points, joints, ids[k:], pivot, _align(joints[ids[k + 1]] - pivot, target))


def _straighten_legs(points: list[np.ndarray], joints: np.ndarray) -> None:
    """Make each leg straight in the side view (Anny's knee stands forward of the
    hip-ankle line, a slight bend): thigh and shin are turned onto the hip-to-ankle line with
    its forward lean removed, keeping the legs' natural splay; the foot is turned back so the
    sole stays level. Knee angle 0 is then a straight knee."""
    index = {name: i for i, name in enumerate(JOINTS)}
    for side in "LR":
        hip, knee, ankle, toe = (index[f"{side}_{n}"] for n in ("Hip", "Knee", "Ankle", "Toe"))
        line = joints[ankle] - joints[hip]
        line[1] = 0.0
        line /= np.linalg.norm(line)
        net = Rotation.identity()
        for seg, below in ((hip, [hip, knee, ankle, toe]), (knee, [knee, ankle, toe])):
            pivot = joints[seg].copy()
            child = knee if seg == hip else ankle
            rot = _align(joints[child] - pivot, line)
            _turn(points, joints, below, pivot, rot)
            net = rot * net
        _turn(points, joints, [ankle, toe], joints[ankle].copy(), net.inv())


def _flatten_soles(points: list[np.ndarray]) -> float:
    """Press each foot's lowest band of vertices onto one horizontal sole plane; return its z."""
    feet = [JOINTS.index(n) for n in ("L_Ankle", "L_Toe", "R_Ankle", "R_Toe")]
    sole = min(points[i][:, 2].min() for i in feet)
    for i in feet:
        p = points[i]
        p[:, 2] = np.where(p[:, 2] < sole + SOLE_BAND_M, sole, p[:, 2])
    return sole


@functools.lru_cache(maxsize=64)
def _segmented(phenotype_items: tuple[tuple[str, float], ...]) -> SegmentedBody:
    phenotype = dict(phenotype_items)
    vertices, heads = _rest_mesh(phenotype)
    labels = list(anny_model().bone_labels)
    joints = np.stack([heads[[labels.index(b) for b in JOINT_ANCHORS[j]]].mean(axis=0) for j in JOINTS])
    seg = _segment_of_vertex()
    points = [vertices[seg == i].copy() for i in range(len(JOINTS))]
    _t_pose_arms(points, joints)
    _straighten_legs(points, joints)
    sole = _flatten_soles(points)
    offset = np.array([0.0, 0.0, -sole])
    points = [p + offset for p in points]
    joints = joints + offset
    for p in points:
        p.setflags(write=False)
    joints.setflags(write=False)
    top = max(p[:, 2].max() for p in points)
    return SegmentedBody(points=tuple(points), joints=joints, mesh_height=float(top))


def segmented_body(phenotype: dict[str, float]) -> SegmentedBody:
    """The 24-segment T-pose point clouds of Anny for ``phenotype`` (cached per phenotype)."""
    unknown = set(phenotype) - set(PHENOTYPES)
    if unknown:
        raise ValueError(f"unknown Anny phenotype(s) {sorted(unknown)}; expected {PHENOTYPES}")
    return _segmented(tuple((k, float(phenotype[k])) for k in PHENOTYPES))


def anny_mesh_height(phenotype: dict[str, float]) -> float:
    """Height of Anny's own rest mesh (top of the head to the lowest sole vertex), metres."""
    vertices, _ = _rest_mesh({k: float(phenotype[k]) for k in PHENOTYPES})
    return float(vertices[:, 2].max() - vertices[:, 2].min())
