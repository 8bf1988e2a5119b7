"""The body partition of the hierarchical sampler, as data a config can change.

The paper optimizes "global motion and torso first, then each limb", 6-7 DoFs a stage; five
stages of 7 cannot cover 39 DoFs, so the default partition has five stages covering all 39:

=========  =====================================  ====  ==============
stage      DoFs                                   n     particles 2n+P
=========  =====================================  ====  ==============
torso      6 global + spine (3) + neck (2)        11    62
left_arm   clavicle 2, shoulder 3, elbow, wrist 2  8    56
right_arm  same                                    8    56
left_leg   hip 3, knee, ankle 2                    6    52
right_leg  same                                    6    52
=========  =====================================  ====  ==============

(P = 40, the paper's.) A stage is a name and a list of DoF names or prefixes ("l_shoulder"
selects l_shoulder_flex, l_shoulder_abd, l_shoulder_twist).
"""

from __future__ import annotations

from mocap.body.skeleton import DOF_NAMES
from mocap.errors import ConfigError

DEFAULT_PARTITION: dict[str, list[str]] = {
    "torso": ["root", "spine", "neck"],
    "left_arm": ["l_clavicle", "l_shoulder", "l_elbow", "l_wrist"],
    "right_arm": ["r_clavicle", "r_shoulder", "r_elbow", "r_wrist"],
    "left_leg": ["l_hip", "l_knee", "l_ankle"],
    "right_leg": ["r_hip", "r_knee", "r_ankle"],
}


def resolve_partition(
    stages: dict[str, list[str]], require_all: bool = True
) -> dict[str, list[int]]:
    """Turn stage specs (DoF names or prefixes) into DoF indices.

    Raises ConfigError when a spec matches nothing, a DoF is in two stages, or (with
    ``require_all``) some DoF is in none.
    """
    out: dict[str, list[int]] = {}
    owner: dict[int, str] = {}
    for stage, specs in stages.items():
        idx: list[int] = []
        for spec in specs:
            hits = [i for i, n in enumerate(DOF_NAMES) if n == spec or n.startswith(spec + "_")]
            if not hits:
                raise ConfigError(f"partition stage '{stage}': '{spec}' matches no DoF")
            for i in hits:
                if i in owner and owner[i] != stage:
                    raise ConfigError(
                        f"partition: DoF '{DOF_NAMES[i]}' is in stages '{owner[i]}' and '{stage}'"
                    )
                owner[i] = stage
                if i not in idx:
                    idx.append(i)
        out[stage] = sorted(idx)
    if require_all:
        missing = [n for i, n in enumerate(DOF_NAMES) if i not in owner]
        if missing:
            raise ConfigError(f"partition leaves DoFs uncovered: {', '.join(missing)}")
    return out


def particle_count(n_dofs: int, extra: int = 40) -> int:
    """2n + P particles for a stage of n DoFs (P = 40 in the paper)."""
    return 2 * n_dofs + extra
