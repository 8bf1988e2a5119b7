"""The anny body model (MakeHuman mesh, ``cmu_mb`` rig) as the source of the character.

anny builds its ``cmu_mb`` rig in about a minute on first use and caches it itself (under
``ANNY_CACHE_DIR``, default ``~/.cache/anny``); later loads take well under a second. This
module loads it once per process and answers rest meshes and bone positions for a phenotype.
"""

from __future__ import annotations

import contextlib
import functools
import io
import logging
import os
import warnings

import torch

from mocap.errors import InputError

#: anny phenotype parameters, each in [0, 1]; 0.5 is anny's average (our default template).
PHENOTYPE_NAMES: tuple[str, ...] = ("gender", "age", "muscle", "weight", "height", "proportions")
RIG = "cmu_mb"


def cache_dir() -> str:
    """Folder where the project caches what it derives (``MOCAP_CACHE_DIR``)."""
    path = os.environ.get("MOCAP_CACHE_DIR", os.path.join(os.path.expanduser("~"), ".cache", "mocap"))
    os.makedirs(path, exist_ok=True)
    return path


@functools.lru_cache(maxsize=1)
def anny_model():
    """The anny full-body model on the ``cmu_mb`` rig (31 bones), built or loaded from cache."""
    logging.getLogger("anny").setLevel(logging.WARNING)
    # warp prints its banner to stdout on import; keep our command line output clean.
    with contextlib.redirect_stdout(io.StringIO()), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        import anny

        model = anny.Anny(rig=RIG, topology="anny")
    model.eval()
    return model


def check_phenotype(phenotype: dict[str, float] | None) -> dict[str, float]:
    """Complete and validate a phenotype dict (unknown names and values outside [0, 1] refused)."""
    out = {k: 0.5 for k in PHENOTYPE_NAMES}
    for k, v in (phenotype or {}).items():
        if k not in PHENOTYPE_NAMES:
            raise InputError(f"unknown phenotype '{k}' (known: {', '.join(PHENOTYPE_NAMES)})")
        v = float(v)
        if not (0.0 <= v <= 1.0):
            raise InputError(f"phenotype '{k}' = {v} is outside [0, 1]")
        out[k] = v
    return out


@torch.no_grad()
def full_rest(phenotype: dict[str, float] | None = None) -> dict[str, torch.Tensor]:
    """Rest mesh and bones of the full anny mesh for a phenotype (float64).

    The mesh is lifted so that its lowest point is on the floor z = 0.

    Returns:
        dict with ``vertices`` (N, 3), ``faces`` (F, 3), ``heads``/``tails`` (31, 3) bone ends,
        ``bone_names`` (list of 31), ``weights`` (N, 31) dense skinning weights.
    """
    model = anny_model()
    ph = check_phenotype(phenotype)
    out = model(phenotype_kwargs={k: torch.tensor([v], dtype=torch.float64) for k, v in ph.items()})
    N = out["rest_vertices"].shape[1]
    # anny centres the body at the origin; we stand it on the floor (z = 0) at rest.
    lift = torch.tensor([0.0, 0.0, -float(out["rest_vertices"][0, :, 2].min())], dtype=torch.float64)
    dense = torch.zeros(N, len(model.bone_labels), dtype=torch.float64)
    dense.scatter_add_(1, model.vertex_bone_indices.long(), model.vertex_bone_weights.double())
    return {
        "vertices": out["rest_vertices"][0].double() + lift,
        "faces": model.faces.long(),
        "heads": out["rest_bone_heads"][0].double() + lift,
        "tails": out["rest_bone_tails"][0].double() + lift,
        "bone_names": list(model.bone_labels),
        "weights": dense,
    }


@functools.lru_cache(maxsize=1)
def full_uv() -> torch.Tensor:
    """Per-vertex UV of the full mesh (N, 2): the first face corner that uses each vertex."""
    model = anny_model()
    faces = model.faces.long().flatten()
    corner_uv = model.texture_coordinates[model.face_texture_coordinate_indices.long().flatten()]
    uv = torch.zeros(int(model.template_vertices.shape[0]), 2, dtype=torch.float64)
    order = torch.arange(len(faces) - 1, -1, -1)  # reversed so the first corner wins the write
    uv[faces[order]] = corner_uv[order].double()
    return uv


@functools.lru_cache(maxsize=1)
def coco_regressor() -> tuple[torch.Tensor, list[str]]:
    """anny's COCO keypoint regressor over the full mesh: weights (K, N) and labels."""
    import anny

    reg = anny.KeypointsRegressor.coco(anny_model())
    return reg.regression_weights.double(), list(reg.labels)
