"""The rig families whose BVH files animation pipelines write, and what their joint names say.

``find_joint_map`` (``controller.motion.formats.bvh``) reads every rig the same way: a name's
side and body word, then the tree. Most pipelines' names need nothing more; a family is listed
here with the few facts about its names that the rule cannot know (a prefix to drop, a joint
whose name does not say what it is), and the helper-bone words that mark joints to fold into
their segment. Identifying the family costs one pattern match on the names.

The families and their names (left side shown; fingers and toes beyond the toe base are
dropped, helper bones fold into the segment they sit on):
  * Mixamo: ``mixamorig:Hips > Spine > Spine1 > Spine2 > Neck > Head``, ``LeftShoulder >
    LeftArm > LeftForeArm > LeftHand > LeftHandMiddle1``, ``LeftUpLeg > LeftLeg > LeftFoot >
    LeftToeBase``; centimetres, Y up, world-aligned rest frames (a T-pose).
  * HumanIK / MotionBuilder, Rokoko, CMU: the same names without the namespace, ``Spine1..4``,
    roll bones ``LeftArmRoll``, ``LeftForeArmRoll``, ``LeftUpLegRoll``, ``LeftLegRoll``;
    MotionBuilder exports rotate each joint's rest frame onto its bone.
  * Character Creator / iClone: ``CC_Base_BoneRoot > CC_Base_Hip > CC_Base_Pelvis >
    CC_Base_L_Thigh > CC_Base_L_Calf > CC_Base_L_Foot > CC_Base_L_ToeBase``, ``CC_Base_Hip >
    CC_Base_Waist > CC_Base_Spine01 > CC_Base_Spine02 > CC_Base_NeckTwist01 > CC_Base_Head``,
    ``CC_Base_L_Clavicle > CC_Base_L_Upperarm > CC_Base_L_Forearm > CC_Base_L_Hand >
    CC_Base_L_Mid1``; twist bones ``CC_Base_L_UpperarmTwist01``, share bones
    ``CC_Base_L_ElbowShareBone``; about 100 joints, rest frames along the bones.
  * Unreal mannequin: ``root > pelvis > spine_01..05 > neck_01 > head``, ``clavicle_l >
    upperarm_l > lowerarm_l > hand_l > middle_01_l``, ``thigh_l > calf_l > foot_l > ball_l``,
    twist bones ``upperarm_twist_01_l``, IK bones under ``root``; Z up, centimetres.
  * Blender Rigify metarig: ``spine`` (the hips) ``> spine.001..003 > spine.004`` (neck) ``>
    spine.005 > spine.006`` (the head: its name does not say so), ``shoulder.L > upper_arm.L >
    forearm.L > hand.L``, ``thigh.L > shin.L > foot.L > toe.L``; a generated rig's
    ``DEF-``/``ORG-`` prefixes; Z up, metres.
  * Daz Genesis: ``hip > pelvis > lThighBend > lThighTwist > lShin > lFoot > lToe``, ``chestUpper
    > lCollar > lShldrBend > lShldrTwist > lForearmBend > lForearmTwist > lHand`` (twist bones
    inside the chain), ``neckLower > neckUpper > head``.
  * 3ds Max Biped (``Bip01 L Thigh``), the CMU/Acclaim (``lhumerus``) and Poser/Second Life
    (``lShldr``) namings are read by the rule alone (no entry needed).
"""
from __future__ import annotations

import re
from dataclasses import dataclass, field

__all__ = ["HELPER_WORDS", "RIG_FAMILIES", "RigFamily", "identify_rig"]

HELPER_WORDS = ("twist", "roll", "share", "corrective", "helper")
"""Words that mark a helper bone (twist, roll, share, corrective): it carries part of its
segment's twist or a skinning correction, never a joint of its own, so it is never mapped and
folds into the segment it sits on (its rotation is in its children's world rotations; one
inside the chain, between a joint and the next, gives the segment its rotation where it
carries the segment's twist: ``bvh.fold_chain_helpers``)."""


@dataclass(frozen=True)
class RigFamily:
    """One pipeline's naming: ``marker`` matches (``re.search``) at least one of its joint
    names and no joint of the other families; ``prefix`` is removed from the start of every
    name before it is read; ``aliases`` read a joint (by its name after the prefix) as another
    name, for joints whose names do not say what they are."""

    name: str
    marker: str
    prefix: str | None = None
    aliases: dict[str, str] = field(default_factory=dict)

    def read_as(self, name: str) -> str:
        """The name that the joint ``name`` is read as: prefix dropped, alias applied."""
        if self.prefix is not None:
            name = re.sub(self.prefix, "", name, count=1)
        return self.aliases.get(name, name)


RIG_FAMILIES: tuple[RigFamily, ...] = (
    RigFamily("Mixamo", r"^mixamorig\d*:"),
    RigFamily("Character Creator / iClone", r"^CC_Base_", prefix=r"^(CC_Base_|RL_)"),
    RigFamily("Unreal mannequin", r"^(thigh|calf|upperarm|lowerarm)_[lr]$"),
    RigFamily("Blender Rigify", r"^((DEF|ORG)-)?spine\.00[1-6]$", prefix=r"^(DEF|ORG|MCH)-",
              aliases={"spine.004": "neck", "spine.006": "head"}),
    RigFamily("Daz Genesis", r"^[lr](ShldrBend|ThighBend)$"),
    RigFamily("HumanIK / MotionBuilder / Rokoko", r"^(Left|Right)(UpLeg|ForeArm)$"),
)
"""The families recognised, the most specific marker first (Mixamo's names are HumanIK's
behind a namespace)."""


def identify_rig(names: list[str]) -> RigFamily | None:
    """The first family in ``RIG_FAMILIES`` with a joint name matching its marker, else None
    (the names are then read by the rule alone)."""
    for family in RIG_FAMILIES:
        pattern = re.compile(family.marker)
        if any(pattern.search(n) for n in names):
            return family
    return None
