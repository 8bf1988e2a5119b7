"""Joint names of the CMU MotionBuilder-friendly BVH skeleton (anny's ``cmu_mb`` rig) and their variants.

The canonical names are anny's ``cmu_mb`` bone labels (31 bones). Conversions of the CMU data
differ in a few names (``LeftHandIndex1`` for ``LeftHandFinger1``, namespaced names such as
``Subject:Hips``); :func:`canonical_names` maps them, and refuses a file whose joints it cannot
map with a MotionError listing the names it expects.
"""

from __future__ import annotations

from mocap.errors import MotionError

#: anny cmu_mb bones, parent first (the CMU MotionBuilder BVH hierarchy).
CMU_JOINTS: tuple[str, ...] = (
    "Hips", "LHipJoint", "LeftUpLeg", "LeftLeg", "LeftFoot", "LeftToeBase",
    "RHipJoint", "RightUpLeg", "RightLeg", "RightFoot", "RightToeBase",
    "LowerBack", "Spine", "Spine1", "Neck", "Neck1", "Head",
    "LeftShoulder", "LeftArm", "LeftForeArm", "LeftHand", "LeftFingerBase", "LeftHandFinger1", "LThumb",
    "RightShoulder", "RightArm", "RightForeArm", "RightHand", "RightFingerBase", "RightHandFinger1", "RThumb",
)  # fmt: skip

#: Joints a motion must have to drive a body: the others follow their parent when absent.
REQUIRED: tuple[str, ...] = (
    "Hips", "LeftUpLeg", "LeftLeg", "LeftFoot", "RightUpLeg", "RightLeg", "RightFoot",
    "Spine", "Head", "LeftArm", "LeftForeArm", "LeftHand", "RightArm", "RightForeArm", "RightHand",
)  # fmt: skip

#: Known spellings of the same joints in other conversions (lower case -> canonical).
ALIASES: dict[str, str] = {
    "lefthandindex1": "LeftHandFinger1",
    "righthandindex1": "RightHandFinger1",
    "lefthandthumb1": "LThumb",
    "righthandthumb1": "RThumb",
    "leftthumb": "LThumb",
    "rightthumb": "RThumb",
    "lthumb1": "LThumb",
    "rthumb1": "RThumb",
    "lefttoe": "LeftToeBase",
    "righttoe": "RightToeBase",
    "lhip": "LHipJoint",
    "rhip": "RHipJoint",
    "spine2": "Spine1",
    "neck2": "Neck1",
}
_CANON = {n.lower(): n for n in CMU_JOINTS}


def canonical_name(name: str) -> str | None:
    """The canonical CMU MB name of a joint name, or None when it is not one of them."""
    base = name.split(":")[-1].split("|")[-1].strip()  # namespaces of MotionBuilder / Maya exports
    key = base.lower()
    return _CANON.get(key) or ALIASES.get(key)


def canonical_names(names: list[str], source: str = "BVH") -> list[str]:
    """Map every joint name of a file to its canonical name.

    Raises MotionError listing the expected names when a joint is unknown, appears twice after
    mapping, or a required joint is missing.
    """
    out, unknown = [], []
    for n in names:
        c = canonical_name(n)
        if c is None:
            unknown.append(n)
        out.append(c)
    expected = ", ".join(CMU_JOINTS)
    if unknown:
        raise MotionError(
            f"{source}: joints {', '.join(unknown[:6])}{' ...' if len(unknown) > 6 else ''} are not in "
            f"the CMU MotionBuilder skeleton (expected names: {expected})"
        )
    dup = sorted({c for c in out if out.count(c) > 1})
    if dup:
        raise MotionError(f"{source}: joint {dup[0]} appears twice after name mapping (expected names: {expected})")
    missing = [r for r in REQUIRED if r not in out]
    if missing:
        raise MotionError(
            f"{source}: missing joints {', '.join(missing)} of the CMU MotionBuilder skeleton "
            f"(expected names: {expected})"
        )
    return out
