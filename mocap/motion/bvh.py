"""BVH files: a generic reader, writer and forward kinematics, in the file's own frame and units.

A :class:`BVH` holds the hierarchy (joint names, parents, rest offsets, channel lists, end sites)
and the raw channel values per frame, exactly as the file has them. Conventions followed (those of
the CMU / MotionBuilder exports and of most BVH tools):

- rotation channels of a joint compose intrinsically in the order listed: ``Zrotation Yrotation
  Xrotation`` gives ``L = Rz(z) @ Ry(y) @ Rx(x)``, angles in degrees;
- a joint with position channels takes them as its translation relative to its parent (its
  ``OFFSET`` is then only the rest value); other joints translate by their ``OFFSET``;
- world transforms compose parent first: ``G_j = G_parent @ L_j``, ``p_j = p_parent + G_parent @
  translation_j``.

Mapping a file onto a particular skeleton (which names mean what, which axis is up, what the
units are) is not done here; see :mod:`mocap.motion.clip`.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from mocap.errors import MotionError

ROTATION_CHANNELS = ("Xrotation", "Yrotation", "Zrotation")
POSITION_CHANNELS = ("Xposition", "Yposition", "Zposition")
_ALL_CHANNELS = {c.lower(): c for c in ROTATION_CHANNELS + POSITION_CHANNELS}


@dataclass
class BVH:
    """One BVH file's content.

    Attributes:
        names: (J,) joint names, parent before child (file order).
        parents: (J,) int, -1 for the root.
        offsets: (J, 3) rest offsets from the parent joint, file units.
        channels: per joint, the channel names in file order (``Xposition``, ``Zrotation``...).
        end_sites: joint index -> (3,) offset of its End Site.
        frame_time: seconds per frame.
        values: (T, C) channel values, C = total number of channels, file order.
    """

    names: list[str]
    parents: np.ndarray
    offsets: np.ndarray
    channels: list[tuple[str, ...]]
    end_sites: dict[int, np.ndarray] = field(default_factory=dict)
    frame_time: float = 1.0 / 120.0
    values: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))

    @property
    def num_frames(self) -> int:
        return int(self.values.shape[0])

    @property
    def num_joints(self) -> int:
        return len(self.names)

    @property
    def fps(self) -> float:
        return 1.0 / self.frame_time

    def index(self, name: str) -> int:
        try:
            return self.names.index(name)
        except ValueError:
            raise MotionError(f"BVH has no joint '{name}' (joints: {', '.join(self.names)})") from None

    def channel_slices(self) -> list[slice]:
        """Per joint, its columns in :attr:`values`."""
        out, start = [], 0
        for ch in self.channels:
            out.append(slice(start, start + len(ch)))
            start += len(ch)
        return out

    def local_rotations(self) -> np.ndarray:
        """(T, J, 3, 3) rotation of every joint relative to its parent (identity without channels)."""
        T, J = self.num_frames, self.num_joints
        out = np.broadcast_to(np.eye(3), (T, J, 3, 3)).copy()
        for j, (sl, ch) in enumerate(zip(self.channel_slices(), self.channels)):
            cols = self.values[:, sl]
            for k, name in enumerate(ch):
                if name in ROTATION_CHANNELS:
                    axis = ROTATION_CHANNELS.index(name)
                    out[:, j] = out[:, j] @ _axis_rotation(axis, np.radians(cols[:, k]))
        return out

    def local_translations(self) -> np.ndarray:
        """(T, J, 3) translation of every joint relative to its parent, file units."""
        T, J = self.num_frames, self.num_joints
        out = np.broadcast_to(self.offsets, (T, J, 3)).copy()
        for j, (sl, ch) in enumerate(zip(self.channel_slices(), self.channels)):
            cols = self.values[:, sl]
            pos = [k for k, name in enumerate(ch) if name in POSITION_CHANNELS]
            if pos:
                out[:, j] = 0.0  # position channels replace the offset
                for k in pos:
                    out[:, j, POSITION_CHANNELS.index(ch[k])] = cols[:, k]
        return out

    def forward_kinematics(self) -> tuple[np.ndarray, np.ndarray]:
        """World rotations (T, J, 3, 3) and positions (T, J, 3) in the file's frame and units."""
        L = self.local_rotations()
        tr = self.local_translations()
        G = np.empty_like(L)
        p = np.empty_like(tr)
        for j, par in enumerate(self.parents):
            if par < 0:
                G[:, j], p[:, j] = L[:, j], tr[:, j]
            else:
                G[:, j] = G[:, par] @ L[:, j]
                p[:, j] = p[:, par] + (G[:, par] @ tr[:, j, :, None])[..., 0]
        return G, p

    def end_site_positions(self, G: np.ndarray | None = None, p: np.ndarray | None = None) -> dict[int, np.ndarray]:
        """World positions (T, 3) of every End Site, keyed by its joint."""
        if G is None or p is None:
            G, p = self.forward_kinematics()
        return {j: p[:, j] + G[:, j] @ off for j, off in self.end_sites.items()}

    def rest_positions(self) -> np.ndarray:
        """(J, 3) joint positions with every channel at zero (the offsets chained)."""
        p = np.zeros((self.num_joints, 3))
        for j, par in enumerate(self.parents):
            p[j] = self.offsets[j] + (p[par] if par >= 0 else 0.0)
        return p

    def subset_frames(self, frames: np.ndarray | slice) -> "BVH":
        """The same hierarchy with only some frames."""
        return BVH(list(self.names), self.parents.copy(), self.offsets.copy(), list(self.channels),
                   dict(self.end_sites), self.frame_time, self.values[frames].copy())


def _axis_rotation(axis: int, angle: np.ndarray) -> np.ndarray:
    """(T,) angles -> (T, 3, 3) rotations about a coordinate axis."""
    c, s = np.cos(angle), np.sin(angle)
    R = np.zeros(angle.shape + (3, 3))
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    R[..., axis, axis] = 1.0
    R[..., i, i] = c
    R[..., j, j] = c
    R[..., i, j] = -s
    R[..., j, i] = s
    return R


def euler_from_matrix(R: np.ndarray, order: str = "ZYX") -> np.ndarray:
    """Intrinsic Euler angles (degrees) of rotations, in the channel order ``order``.

    R (..., 3, 3) -> (..., 3) with angle k about axis ``order[k]``, so that ``Rz @ Ry @ Rx == R``
    for ``"ZYX"``. Angles are unwrapped along the first axis when R is a sequence.
    """
    from scipy.spatial.transform import Rotation

    shape = R.shape[:-2]
    ang = Rotation.from_matrix(R.reshape(-1, 3, 3)).as_euler(order.upper(), degrees=True)
    ang = ang.reshape(shape + (3,))
    if len(shape) >= 1 and shape[0] > 1:
        ang = np.degrees(np.unwrap(np.radians(ang), axis=0))
    return ang


# ----------------------------------------------------------------------------- reading

_TOKEN = re.compile(r"[{}]|[^\s{}]+")


def read_bvh(path: str | os.PathLike) -> BVH:
    """Read a BVH file (MotionError naming the file and the problem if it is not one)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except FileNotFoundError:
        raise MotionError(f"{path}: BVH file not found") from None
    except OSError as e:
        raise MotionError(f"{path}: cannot read the BVH file ({e.__class__.__name__})") from None
    return parse_bvh(text, source=str(path))


def parse_bvh(text: str, source: str = "BVH") -> BVH:
    """Parse the text of a BVH file."""
    head, _, motion = _split_motion(text, source)
    names, parents, offsets, channels, end_sites = _parse_hierarchy(head, source)
    frame_time, values = _parse_motion(motion, sum(len(c) for c in channels), source)
    return BVH(names, np.asarray(parents, dtype=np.int64), np.asarray(offsets, dtype=np.float64).reshape(-1, 3),
               channels, end_sites, frame_time, values)


def _split_motion(text: str, source: str) -> tuple[str, str, str]:
    m = re.search(r"^\s*MOTION\s*$", text, flags=re.M)
    if not text.lstrip().upper().startswith("HIERARCHY"):
        raise MotionError(f"{source}: not a BVH file (it must start with HIERARCHY)")
    if m is None:
        raise MotionError(f"{source}: BVH has no MOTION section")
    return text[: m.start()], "MOTION", text[m.end():]


def _parse_hierarchy(text: str, source: str):
    tokens = _TOKEN.findall(text)
    names: list[str] = []
    parents: list[int] = []
    offsets: list[list[float]] = []
    channels: list[tuple[str, ...]] = []
    end_sites: dict[int, np.ndarray] = {}
    stack: list[int] = []  # open joints; -2 marks an open End Site
    i = 1  # after HIERARCHY

    def need(n: int) -> list[str]:
        if i + n > len(tokens):
            raise MotionError(f"{source}: BVH hierarchy ends early")
        return tokens[i:i + n]

    def number(tok: str) -> float:
        try:
            return float(tok)
        except ValueError:
            raise MotionError(f"{source}: expected a number in the hierarchy, got '{tok}'") from None

    pending: int | None = None  # joint (or -2) whose '{' comes next
    while i < len(tokens):
        tok = tokens[i]
        up = tok.upper()
        if up in ("ROOT", "JOINT"):
            (name,) = need(2)[1:]
            if up == "ROOT" and names:
                raise MotionError(f"{source}: BVH with several ROOT joints is not supported")
            if up == "JOINT" and not stack:
                raise MotionError(f"{source}: JOINT '{name}' outside the ROOT")
            if name in names:
                raise MotionError(f"{source}: joint '{name}' appears twice")
            parent = stack[-1] if stack else -1
            if parent == -2:
                raise MotionError(f"{source}: joint '{name}' inside an End Site")
            names.append(name)
            parents.append(parent)
            offsets.append([0.0, 0.0, 0.0])
            channels.append(())
            pending = len(names) - 1
            i += 2
        elif up == "END":
            if not stack or stack[-1] < 0:
                raise MotionError(f"{source}: End Site outside a joint")
            pending = -2
            end_owner = stack[-1]
            i += 2  # End Site
        elif tok == "{":
            if pending is None:
                raise MotionError(f"{source}: unexpected '{{' in the hierarchy")
            stack.append(pending)
            pending = None
            i += 1
        elif tok == "}":
            if not stack:
                raise MotionError(f"{source}: unbalanced '}}' in the hierarchy")
            stack.pop()
            i += 1
        elif up == "OFFSET":
            vals = [number(t) for t in need(4)[1:]]
            if not stack:
                raise MotionError(f"{source}: OFFSET outside a joint")
            if stack[-1] == -2:
                end_sites[end_owner] = np.asarray(vals, dtype=np.float64)
            else:
                offsets[stack[-1]] = vals
            i += 4
        elif up == "CHANNELS":
            if not stack or stack[-1] < 0:
                raise MotionError(f"{source}: CHANNELS outside a joint")
            try:
                n = int(need(2)[1])
            except ValueError:
                raise MotionError(f"{source}: bad CHANNELS count '{tokens[i + 1]}'") from None
            chans = need(2 + n)[2:]
            canon = []
            for c in chans:
                if c.lower() not in _ALL_CHANNELS:
                    raise MotionError(f"{source}: unknown channel '{c}' of joint '{names[stack[-1]]}'")
                canon.append(_ALL_CHANNELS[c.lower()])
            channels[stack[-1]] = tuple(canon)
            i += 2 + n
        else:
            raise MotionError(f"{source}: unexpected '{tok}' in the BVH hierarchy")
    if stack:
        raise MotionError(f"{source}: BVH hierarchy has unclosed braces")
    if not names:
        raise MotionError(f"{source}: BVH hierarchy has no ROOT joint")
    return names, parents, offsets, channels, end_sites


def _parse_motion(text: str, n_channels: int, source: str) -> tuple[float, np.ndarray]:
    m_frames = re.search(r"Frames:\s*(\d+)", text)
    m_time = re.search(r"Frame\s+Time:\s*([-+0-9.eE]+)", text)
    if m_frames is None or m_time is None:
        raise MotionError(f"{source}: BVH MOTION section needs 'Frames:' and 'Frame Time:' lines")
    n_frames = int(m_frames.group(1))
    frame_time = float(m_time.group(1))
    if not frame_time > 0:
        raise MotionError(f"{source}: BVH frame time must be positive, got {frame_time}")
    body = text[m_time.end():]
    try:
        flat = np.array(body.split(), dtype=np.float64)
    except ValueError:
        raise MotionError(f"{source}: BVH motion data contains a non-number") from None
    if n_channels == 0:
        return frame_time, np.zeros((n_frames, 0))
    if flat.size < n_frames * n_channels:
        got = flat.size // n_channels
        raise MotionError(f"{source}: BVH says {n_frames} frames but has data for {got}")
    values = flat[: n_frames * n_channels].reshape(n_frames, n_channels)
    if not np.isfinite(values).all():
        raise MotionError(f"{source}: BVH motion data contains NaN or inf")
    return frame_time, values


# ----------------------------------------------------------------------------- writing


def format_bvh(bvh: BVH, precision: int = 5) -> str:
    """The text of a BVH file (tabs, LF line ends, as the CMU conversions)."""
    children: list[list[int]] = [[] for _ in bvh.names]
    for j, p in enumerate(bvh.parents):
        if p >= 0:
            children[p].append(j)
    lines = ["HIERARCHY"]

    def fmt(v) -> str:
        return " ".join(_num(x, precision) for x in v)

    def emit(j: int, depth: int) -> None:
        ind = "\t" * depth
        lines.append(f"{ind}{'ROOT' if bvh.parents[j] < 0 else 'JOINT'} {bvh.names[j]}")
        lines.append(ind + "{")
        lines.append(f"{ind}\tOFFSET {fmt(bvh.offsets[j])}")
        lines.append(f"{ind}\tCHANNELS {len(bvh.channels[j])} {' '.join(bvh.channels[j])}".rstrip())
        for c in children[j]:
            emit(c, depth + 1)
        if j in bvh.end_sites:
            lines.append(f"{ind}\tEnd Site")
            lines.append(ind + "\t{")
            lines.append(f"{ind}\t\tOFFSET {fmt(bvh.end_sites[j])}")
            lines.append(ind + "\t}")
        lines.append(ind + "}")

    roots = [j for j, p in enumerate(bvh.parents) if p < 0]
    if len(roots) != 1:
        raise MotionError(f"a BVH needs exactly one root joint, got {len(roots)}")
    emit(roots[0], 0)
    # The file's channel columns follow the order joints are written in (depth first).
    written = _depth_first(children, roots[0])
    sl = bvh.channel_slices()
    cols = np.concatenate([np.arange(sl[j].start, sl[j].stop) for j in written]).astype(np.int64)
    lines.append("MOTION")
    lines.append(f"Frames: {bvh.num_frames}")
    lines.append(f"Frame Time: {bvh.frame_time:.7f}")
    for row in np.round(bvh.values[:, cols], precision) + 0.0:  # + 0.0: no "-0.000"
        lines.append(" ".join(f"{x:.{precision}f}" for x in row))
    return "\n".join(lines) + "\n"


def _num(x: float, precision: int) -> str:
    return f"{round(float(x), precision) + 0.0:.{precision}f}"


def write_bvh(path: str | os.PathLike, bvh: BVH, precision: int = 5) -> Path:
    """Write a BVH file (atomically: a temporary file renamed into place)."""
    order = _parent_first(bvh)
    if order is not None:
        raise MotionError(f"BVH joint '{bvh.names[order]}' comes before its parent")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(format_bvh(bvh, precision), encoding="utf-8")
    os.replace(tmp, path)
    return path


def _depth_first(children: list[list[int]], root: int) -> list[int]:
    out, stack = [], [root]
    while stack:
        j = stack.pop()
        out.append(j)
        stack.extend(reversed(children[j]))
    return out


def _parent_first(bvh: BVH) -> int | None:
    for j, p in enumerate(bvh.parents):
        if p >= j:
            return j
    return None
