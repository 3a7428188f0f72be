"""Motion files the tests write themselves, so they need no mocap data."""


def walk_bvh(path):
    """The built-in DeepMimic walk written as a BVH file at ``path`` (a good BVH)."""
    from controller.motion.formats.bvh import write_bvh
    from controller.motion.formats.deepmimic import read_deepmimic
    from controller.motion.library import builtin_motion_files
    walk = next(p for p in builtin_motion_files() if p.stem == "humanoid3d_walk")
    return write_bvh(path, read_deepmimic(walk))
