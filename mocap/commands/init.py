"""``mocap init TAKE``: automatic pose at the starting and key frames, and the actor shape.

Writes ``TAKE/init.json`` (the contract's format). An existing init.json (hand-written or
edited) is kept unless ``--force``; ``--preview`` draws the initial mesh over every view
(``TAKE/init_preview/NAME_%06d.png``), also for a kept init.json.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

HELP = "pose at the starting frame and the key frames, and the actor shape (writes TAKE/init.json)"


def add_arguments(p) -> None:
    p.add_argument("take", type=Path, help="take folder (videos/, cameras.json, sync.json)")
    p.add_argument("--frames", default=None,
                   help="timeline frames, comma separated, the starting frame first (e.g. 0,30); "
                        "default: --start plus the key frames of --track-config")
    p.add_argument("--start", type=int, default=0, help="starting frame when --frames is not given (default 0)")
    p.add_argument("--track-config", type=Path, default=None,
                   help="the tracker config whose key frames to register (default: the tracker's defaults)")
    p.add_argument("--config", type=Path, default=None, help="YAML/TOML settings of the initialization")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override an init setting, e.g. silhouette.steps=0")
    p.add_argument("--cameras", default=None, help="comma-separated camera names to use")
    p.add_argument("--force", action="store_true", help="overwrite an existing TAKE/init.json")
    p.add_argument("--preview", action="store_true", help="write TAKE/init_preview/NAME_FRAME.png over every view")
    p.add_argument("--quiet", action="store_true", help="no progress bars")


def parse_frame_list(text: str, num_frames: int) -> list[int]:
    """``"0,30"`` -> [0, 30] (order kept, duplicates dropped); InputError naming a bad entry."""
    from mocap.errors import InputError

    frames: list[int] = []
    for part in text.split(","):
        part = part.strip()
        try:
            f = int(part)
        except ValueError:
            raise InputError(f"--frames must be comma-separated frame numbers like 0,30, got '{text}'") from None
        if not 0 <= f < num_frames:
            raise InputError(f"--frames: frame {f} is outside the take's frames 0..{num_frames - 1}")
        if f not in frames:
            frames.append(f)
    return frames


def key_frames(args, num_frames: int) -> list[int]:
    """The frames to register: --frames, or the starting frame then the tracker's key frames."""
    from mocap.appearance.keyframes import select_key_frames
    from mocap.config import load_config
    from mocap.errors import InputError
    from mocap.track.config import TrackConfig

    if args.frames:
        return parse_frame_list(args.frames, num_frames)
    if not 0 <= args.start < num_frames:
        raise InputError(f"--start {args.start} is outside the take's frames 0..{num_frames - 1}")
    cfg = load_config(TrackConfig, args.track_config, [])
    keys = select_key_frames(num_frames, cfg.keyframes)
    return [args.start] + [k for k in keys if k != args.start]


def run(args) -> int:
    from mocap.config import load_config
    from mocap.init.config import InitConfig
    from mocap.take import Take

    cfg = load_config(InitConfig, args.config, list(args.set))
    take = Take.open(args.take, cameras=args.cameras.split(",") if args.cameras else None, init="none")
    out = args.take / "init.json"
    progress = not args.quiet
    try:
        if out.exists() and not args.force:
            print(f"kept {out} (hand-written or from an earlier run; --force recomputes it)")
            if args.preview:
                _preview_existing(take, out, progress)
            return 0
        frames = key_frames(args, take.num_frames)
        from mocap.init.pipeline import initialize

        res = initialize(take, frames, cfg, progress=progress)
        tmp = out.with_suffix(".json.tmp")
        tmp.write_text(json.dumps(res.document, indent=1))
        os.replace(tmp, out)
        ph = res.document["shape"]["phenotype"]
        print(f"wrote {out}: {len(frames)} key frames ({', '.join(map(str, frames))}), "
              f"height {ph['height']:.2f} proportions {ph['proportions']:.2f} weight {ph['weight']:.2f}")
        if args.preview:
            from mocap.init.preview import write_previews

            det = (res.observation.views.uv.numpy(), res.observation.views.conf.numpy())
            paths = write_previews(take, res.model, frames, res.poses, args.take / "init_preview", det)
            print(f"preview: {len(paths)} images in {args.take / 'init_preview'}")
    finally:
        take.close()
    return 0


def _preview_existing(take, path: Path, progress: bool) -> None:
    """Previews of a kept init.json (its shape and key-frame poses)."""
    import torch

    from mocap.body import BodyModel
    from mocap.errors import InputError
    from mocap.init.preview import write_previews
    from mocap.take import _read_init

    data = _read_init(take.path, "auto")
    model = BodyModel.create(data.get("shape", {}).get("phenotype", {}))
    frames = [int(k["frame"]) for k in data["keyframes"]]
    bad = [f for f in frames if not 0 <= f < take.num_frames]
    if bad:
        raise InputError(f"{path}: key frame {bad[0]} is outside the take's frames 0..{take.num_frames - 1}")
    poses = torch.stack([model.pose_from_dict(k["pose"]) for k in data["keyframes"]])
    paths = write_previews(take, model, frames, poses, take.path / "init_preview")
    print(f"preview: {len(paths)} images in {take.path / 'init_preview'}")
