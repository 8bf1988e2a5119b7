"""The actor's look: skin, hair, a shirt, trousers and shoes, with woven texture and folds.

Every full-mesh vertex gets a region from its dominant anny bone and its rest position (sleeve,
trouser and collar lines are positions along the bones, so they are smooth on the surface).
A pixel interpolates the one-hot regions and the rest-pose position of its surface point (the
pattern is evaluated there, so it sticks to the body as it moves): base colour, a shirt pattern
(solid, stripes, plaid or print), fine weave noise and darker fold creases.

The outfit is drawn from the seed. Long sleeves in the shirt's colour are the common case, as
are trousers close in colour to the shirt or shoes: the paper's arm/torso and background/body
ambiguities (Fig. 1) are part of the benchmark, not an accident.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch

from mocap.synth.noise import ValueNoise, fbm
from mocap.synth.textures import srgb_to_linear

REGIONS = ("skin", "hair", "shirt", "trousers", "shoes")
R_SKIN, R_HAIR, R_SHIRT, R_TROUSERS, R_SHOES = range(5)

_SHIRTS = [(0.75, 0.12, 0.12), (0.12, 0.20, 0.45), (0.15, 0.45, 0.25), (0.55, 0.55, 0.55), (0.88, 0.88, 0.85),
           (0.85, 0.70, 0.20), (0.45, 0.20, 0.50), (0.20, 0.55, 0.65), (0.85, 0.45, 0.15), (0.25, 0.25, 0.28)]
_TROUSERS = [(0.12, 0.18, 0.35), (0.08, 0.08, 0.09), (0.50, 0.44, 0.32), (0.35, 0.36, 0.38), (0.20, 0.25, 0.18)]
_SHOES = [(0.85, 0.85, 0.85), (0.06, 0.06, 0.06), (0.35, 0.22, 0.12), (0.70, 0.15, 0.12), (0.15, 0.25, 0.55)]
_HAIR = [(0.05, 0.04, 0.035), (0.20, 0.12, 0.07), (0.45, 0.32, 0.16), (0.70, 0.58, 0.35), (0.30, 0.30, 0.30)]
_SKIN_LIGHT, _SKIN_DARK = np.array([0.95, 0.80, 0.69]), np.array([0.42, 0.28, 0.20])


def _lin(rgb) -> np.ndarray:
    return srgb_to_linear(np.asarray(rgb, np.float32))


@dataclass
class Outfit:
    """Linear RGB colours per region, the shirt pattern and the cut."""

    colours: dict[str, np.ndarray]
    shirt_pattern: str
    second_colour: np.ndarray
    pattern_period: float
    long_sleeves: bool
    shorts: bool
    notes: list[str] = field(default_factory=list)


def draw_outfit(rng: np.random.Generator) -> Outfit:
    """A random outfit (see the module doc for the deliberate ambiguities)."""
    skin = _lin(_SKIN_LIGHT + (_SKIN_DARK - _SKIN_LIGHT) * rng.uniform(0, 1))
    shirt = _lin(np.clip(np.asarray(_SHIRTS[int(rng.integers(len(_SHIRTS)))]) * rng.uniform(0.85, 1.15, 3), 0, 1))
    trousers = _lin(_TROUSERS[int(rng.integers(len(_TROUSERS)))])
    notes = []
    if rng.random() < 0.3:  # trousers nearly the shirt's colour: no colour edge at the waist
        trousers = shirt * rng.uniform(0.8, 1.0)
        notes.append("trousers coloured like the shirt")
    shoes = _lin(_SHOES[int(rng.integers(len(_SHOES)))])
    if rng.random() < 0.25:
        shoes = trousers * 0.8
        notes.append("shoes coloured like the trousers")
    hair = _lin(_HAIR[int(rng.integers(len(_HAIR)))])
    pattern = ["solid", "solid", "stripes", "plaid", "print"][int(rng.integers(5))]
    second = _lin(np.clip(np.asarray(_SHIRTS[int(rng.integers(len(_SHIRTS)))]) * 0.9, 0, 1))
    long_sleeves = bool(rng.random() < 0.7)
    shorts = bool(rng.random() < 0.2)
    notes.append(f"{pattern} shirt, {'long' if long_sleeves else 'short'} sleeves, {'shorts' if shorts else 'trousers'}")
    return Outfit({"skin": skin, "hair": hair, "shirt": shirt, "trousers": trousers, "shoes": shoes},
                  pattern, second, float(rng.uniform(0.03, 0.08)), long_sleeves, shorts, notes)


def _along(x: np.ndarray, head: np.ndarray, tail: np.ndarray) -> np.ndarray:
    """Position of points along a bone: 0 at its head, 1 at its tail. (N, 3) -> (N,)."""
    d = tail - head
    return (x - head) @ d / max(float(d @ d), 1e-12)


def vertex_regions(rest: np.ndarray, weights: np.ndarray, bone_names: list[str], heads: np.ndarray,
                   tails: np.ndarray, outfit: Outfit) -> np.ndarray:
    """Region index (N,) of every full-mesh vertex at rest (A-pose, standing on z = 0)."""
    b = {n: k for k, n in enumerate(bone_names)}
    dom = np.asarray(weights).argmax(1)
    names = np.asarray(bone_names)[dom]
    reg = np.full(len(rest), R_SHIRT)
    for side in ("Left", "Right"):
        L = side[0]
        arm = names == f"{side}Arm"
        fore = names == f"{side}ForeArm"
        hand = np.isin(names, [f"{side}Hand", f"{L}Thumb", f"{side}FingerBase", f"{side}HandFinger1"])
        s_arm = _along(rest, heads[b[f"{side}Arm"]], tails[b[f"{side}Arm"]])
        s_fore = _along(rest, heads[b[f"{side}ForeArm"]], tails[b[f"{side}ForeArm"]])
        if outfit.long_sleeves:
            reg[fore & (s_fore > 0.92)] = R_SKIN
        else:
            reg[arm & (s_arm > 0.45)] = R_SKIN
            reg[fore] = R_SKIN
        reg[hand] = R_SKIN
        up = np.isin(names, [f"{side}UpLeg", f"{L}HipJoint"])
        leg = names == f"{side}Leg"
        foot = np.isin(names, [f"{side}Foot", f"{side}ToeBase"])
        s_up = _along(rest, heads[b[f"{side}UpLeg"]], tails[b[f"{side}UpLeg"]])
        s_leg = _along(rest, heads[b[f"{side}Leg"]], tails[b[f"{side}Leg"]])
        reg[up] = R_TROUSERS
        if outfit.shorts:
            reg[up & (s_up > 0.6)] = R_SKIN
            reg[leg] = R_SKIN
        else:
            reg[leg] = R_TROUSERS
        reg[leg & (s_leg > 0.94)] = R_SHOES
        reg[foot] = R_SHOES
    hips = names == "Hips"
    waist = heads[b["Hips"]][2] + 0.06
    reg[hips & (rest[:, 2] < waist)] = R_TROUSERS
    reg[np.isin(names, ["LowerBack"]) & (rest[:, 2] < waist)] = R_TROUSERS
    # neck and head: skin; the collar line sits a little above the neck's base
    neck = np.isin(names, ["Neck", "Neck1", "Head"])
    reg[neck] = R_SKIN
    collar = heads[b["Neck"]][2] + 0.01
    reg[np.isin(names, ["Spine1", "LeftShoulder", "RightShoulder"]) & (rest[:, 2] > collar)] = R_SKIN
    # hair: the top and back of the head
    h0, h1 = heads[b["Head"]], tails[b["Head"]]
    c = (h0 + h1) / 2
    rel = rest - c
    top = rel[:, 2] > -0.005 + 0.045 * np.clip(-(rel[:, 1]) / 0.07, 0, 1)  # higher hairline at the face (-y)
    back = (rel[:, 1] > 0.02) & (rel[:, 2] > -0.06)
    reg[np.isin(names, ["Head", "Neck1"]) & (top | back)] = R_HAIR
    return reg


class ActorLook:
    """Per-vertex attributes of the full mesh and the per-pixel albedo they give.

    attributes: (N, 3 + 5) rest position and one-hot region, interpolated per pixel by the
    renderer (barycentrics of the visible face).
    """

    def __init__(self, rest: np.ndarray, weights: np.ndarray, bone_names: list[str], heads: np.ndarray,
                 tails: np.ndarray, outfit: Outfit, rng: np.random.Generator):
        self.outfit = outfit
        reg = vertex_regions(rest, weights, bone_names, heads, tails, outfit)
        onehot = np.eye(len(REGIONS), dtype=np.float32)[reg]
        self.regions = torch.as_tensor(reg)
        self.attributes = torch.as_tensor(np.concatenate([rest.astype(np.float32), onehot], 1))
        self.colours = torch.as_tensor(np.stack([outfit.colours[r] for r in REGIONS]), dtype=torch.float32)
        self.second = torch.as_tensor(outfit.second_colour, dtype=torch.float32)
        self.weave = ValueNoise(rng)
        self.folds = ValueNoise(rng)
        self.prints = ValueNoise(rng)

    def albedo(self, attrs: torch.Tensor) -> torch.Tensor:
        """(P, 8) interpolated attributes -> (P, 3) linear albedo."""
        p = attrs[:, :3]
        region = attrs[:, 3:].argmax(1)
        col = self.colours[region].clone()
        cloth = (region == R_SHIRT) | (region == R_TROUSERS)
        o = self.outfit
        shirt = region == R_SHIRT
        if o.shirt_pattern != "solid" and bool(shirt.any()):
            q = p[shirt]
            per = o.pattern_period
            if o.shirt_pattern == "stripes":
                m = (torch.sin(2 * np.pi * q[:, 2] / per) * 4).clamp(-1, 1) * 0.5 + 0.5
            elif o.shirt_pattern == "plaid":
                a = (torch.sin(2 * np.pi * q[:, 2] / per) * 3).clamp(-1, 1) * 0.5 + 0.5
                b = (torch.sin(2 * np.pi * (q[:, 0] + q[:, 1]) / per) * 3).clamp(-1, 1) * 0.5 + 0.5
                m = 0.6 * a + 0.4 * b
            else:  # print: blotches
                m = ((fbm(self.prints, q * 14.0, octaves=3) - 0.15) * 6).clamp(0, 1)
            col[shirt] = col[shirt] * (1 - m[:, None]) + self.second * m[:, None]
        # fine weave (cloth), pores (skin), streaks (hair), all small
        w = fbm(self.weave, p * torch.tensor([160.0, 160.0, 160.0]), octaves=2)
        hair = region == R_HAIR
        if bool(hair.any()):
            w[hair] = fbm(self.weave, p[hair] * torch.tensor([260.0, 260.0, 35.0]), octaves=2) * 3
        amp = torch.where(cloth, 0.08, torch.where(region == R_SKIN, 0.04, 0.1))
        col = col * (1 + amp * w)[:, None]
        # fold creases: ridged low-frequency noise darkens cloth along thin lines
        f = fbm(self.folds, p * torch.tensor([11.0, 11.0, 7.0]), octaves=3)
        crease = (1 - f.abs()) ** 6
        dark = torch.where(cloth, 0.45 * crease + 0.12 * f, torch.zeros_like(f))
        col = col * (1 - dark)[:, None].clamp(0, 0.8)
        # shoe soles: a lighter band at the floor
        sole = (region == R_SHOES) & (p[:, 2] < 0.022)
        col[sole] = torch.tensor([0.55, 0.53, 0.5])
        return col.clamp(0, 1)
