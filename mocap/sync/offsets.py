"""Per-camera frame offsets of a take, from the flash or by hand, and ``TAKE/sync.json``.

The contract: ``video_frame = t + offsets[NAME]``, offsets >= 0. The flash fixes the offsets up
to one common shift: it sits at the same timeline frame in every video. The shift is the
``lead``: timeline frame 0 is ``lead`` frames after the flash's first lit frame (the capture
protocol: flash, then the actor holds the starting pose). The default lead is the synthetic
takes' (:data:`DEFAULT_LEAD` = ``mocap.synth.light.FLASH_LEAD``), longer when a flash lasts
longer, so that frame 0 is never lit by it.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

from mocap.errors import InputError
from mocap.sync.flash import Flash, brightness, detect_flash
from mocap.take import check_common_rate, probe_video

#: Timeline frame 0 is this many frames after the flash onset (as ``mocap synth`` makes takes).
DEFAULT_LEAD = 8


@dataclass
class SyncResult:
    """offsets {NAME: int >= 0}; method "flash" or "manual"; flashes {NAME: Flash} (flash only);
    lead: frames from the flash onset to timeline frame 0; confidence in [0, 1] (the weakest
    camera's; 1.0 for manual offsets)."""

    offsets: dict[str, int]
    method: str
    flashes: dict[str, Flash] = field(default_factory=dict)
    lead: int | None = None
    confidence: float = 1.0

    def to_json(self) -> dict:
        out: dict = {"offsets": self.offsets, "method": self.method, "confidence": round(self.confidence, 4)}
        if self.flashes:
            out["lead"] = self.lead
            out["flash"] = {n: {"video_frame": f.frame, "frames": f.frames, "rise": round(f.rise, 2),
                                "snr": round(f.snr, 1), "runner_up_snr": round(f.runner_up, 1),
                                "confidence": round(f.confidence, 4)} for n, f in self.flashes.items()}
        return out


def parse_offsets(text: str, names: list[str]) -> dict[str, int]:
    """``"a=3,b=0"`` -> {"a": 3, "b": 0}, for exactly the take's cameras ``names``."""
    out: dict[str, int] = {}
    for item in filter(None, (s.strip() for s in text.split(","))):
        name, eq, value = item.partition("=")
        name = name.strip()
        if not eq or not name:
            raise InputError(f"--offsets: expected NAME=FRAMES, got '{item}'")
        try:
            v = int(value)
        except ValueError:
            raise InputError(f"--offsets: offset of '{name}' must be an integer, got '{value.strip()}'") from None
        if v < 0:
            raise InputError(f"--offsets: offset of '{name}' must be >= 0, got {v}")
        if name not in names:
            raise InputError(f"--offsets: no camera '{name}' in the take (cameras: {', '.join(names)})")
        out[name] = v
    missing = [n for n in names if n not in out]
    if missing:
        raise InputError(f"--offsets: no offset for camera '{missing[0]}'")
    return {n: out[n] for n in names}


def flash_offsets(videos: dict[str, Path], lead: int | None = None, search_seconds: float | None = 30.0,
                  min_snr: float = 8.0, min_rise: float = 4.0, progress: bool = True) -> SyncResult:
    """Offsets from the flash in every video {NAME: path}.

    Each video's first ``search_seconds`` are decoded (luma only). offsets[NAME] = flash onset in
    NAME + lead. InputError naming the video when one has no flash, when the rates differ or
    vary, or when timeline frame 0 would lie past a video's end.
    """
    from tqdm import tqdm

    infos = {n: probe_video(p) for n, p in videos.items()}
    check_common_rate(infos)
    flashes: dict[str, Flash] = {}
    for n in tqdm(videos, desc="sync", unit="video", disable=not progress or len(videos) < 2):
        b, _ = brightness(videos[n], search_seconds, progress=progress)
        flashes[n] = detect_flash(b, infos[n].fps, min_snr=min_snr, min_rise=min_rise, name=videos[n].name)
    longest = max(f.frames for f in flashes.values())
    if lead is None:
        lead = max(DEFAULT_LEAD, longest + 1)
    elif lead < 0:
        raise InputError(f"--lead must be >= 0, got {lead}")
    offsets = {n: f.frame + int(lead) for n, f in flashes.items()}
    for n, o in offsets.items():
        if o >= infos[n].num_frames:
            raise InputError(
                f"{videos[n].name}: timeline frame 0 (flash at video frame {flashes[n].frame} + lead {lead}) "
                f"is past the video's end ({infos[n].num_frames} frames)"
            )
    conf = min(f.confidence for f in flashes.values())
    return SyncResult(offsets, "flash", flashes, int(lead), conf)


def write_sync(take: str | Path, result: SyncResult) -> Path:
    """Write ``TAKE/sync.json`` (offsets first, then how they were found)."""
    path = Path(take) / "sync.json"
    path.write_text(json.dumps(result.to_json(), indent=2) + "\n", encoding="utf-8")
    return path
