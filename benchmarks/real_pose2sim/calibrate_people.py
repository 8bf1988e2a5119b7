"""Self-calibration of pose2sim-single's four still lab cameras, against their Qualisys calibration.

    python benchmarks/real_pose2sim/calibrate_people.py [OUT.json] [--cameras cam03,cam04] [--sfm]

Runs ``mocap calibrate --method people`` (the actor's keypoints, every one of the 100 frames) on a
take made of links to the videos and compares the result with the imported ``Calib.qca.txt``
(``mocap.calibrate.benchmark.compare_calibrations``: a similarity on the camera centres, then
rotation, position and focal errors). ``--sfm`` also tries structure from motion of the background
and records how it fails (the verified matches between videos).
"""

from __future__ import annotations

import argparse
import json
import sqlite3
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

DATA = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "real" / "pose2sim-single"


def _take(root: Path, cams: list[str]) -> Path:
    take = root / "take"
    (take / "videos").mkdir(parents=True, exist_ok=True)
    for c in cams:
        link = take / "videos" / f"{c}.mp4"
        if not link.exists():
            link.symlink_to((DATA / f"{c}.mp4").resolve())
    return take


def _sfm_matches(work: Path) -> dict:
    db = sqlite3.connect(work / "database.db")
    names = {r[0]: r[1].split("/")[0] for r in db.execute("select image_id, name from images")}
    out: dict[str, list[int]] = {}
    for pid, rows in db.execute("select pair_id, rows from two_view_geometries"):
        b = pid % 2147483647
        a = (pid - b) // 2147483647
        ca, cb = names[int(a)], names[int(b)]
        if ca != cb:
            out.setdefault("/".join(sorted((ca, cb))), []).append(int(rows))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", nargs="?", default="benchmarks/results/calibrate_people_pose2sim.json")
    ap.add_argument("--cameras", default="cam01,cam02,cam03,cam04")
    ap.add_argument("--sfm", action="store_true")
    args = ap.parse_args(argv)
    from mocap.calibrate import CalibrateOptions, SfmOptions, calibrate_take
    from mocap.calibrate.benchmark import compare_calibrations
    from mocap.calibrate.convert import import_take_calibration
    from mocap.calibrate.people import calibrate_take_people
    from mocap.errors import MocapError

    cams = args.cameras.split(",")
    root = Path(tempfile.mkdtemp(prefix="p2s-selfcal-"))
    take = _take(root, cams)
    truth = import_take_calibration(take, DATA / "Calib.qca.txt", out=root / "qualisys.json")
    C = np.stack([-(c.R.numpy().T @ c.t.numpy()) for c in truth])
    distance = float(np.median(np.linalg.norm(C - C.mean(0), axis=1)))  # camera to rig centre
    result: dict = {"what": "issue 7: self-calibration of pose2sim-single's still cameras vs Qualisys",
                    "cameras": cams, "camera_to_rig_centre_m": distance}
    t = time.perf_counter()
    rig, report = calibrate_take_people(take, root / "people.json", cameras=cams, progress=False)
    result["people"] = {"seconds": time.perf_counter() - t, "report": report,
                        "vs_qualisys": compare_calibrations(rig, truth, distance)}
    if args.sfm:
        work = root / "sfm"
        opts = CalibrateOptions(max_frames=3, width=1080, cameras=cams, work=str(work), progress=False,
                                sfm=SfmOptions(mapper="incremental", threads=1))
        try:
            calibrate_take(take, root / "sfm.json", opts)
            result["sfm"] = {"status": "ok"}
        except MocapError as e:
            result["sfm"] = {"status": "failed", "error": str(e)}
        if (work / "database.db").is_file():
            result["sfm"]["verified_matches_between_videos"] = _sfm_matches(work)
        result["sfm"]["options"] = "incremental mapper, 3 frames per video at full width (the global one finds no pair)"
    Path(args.out).write_text(json.dumps(result, indent=1, default=float) + "\n", encoding="utf-8")
    m = result["people"]["vs_qualisys"]
    print(f"people: rotation {m['rotation_deg']['mean']:.2f} deg mean, position {m['position_cm']['mean']:.1f} cm "
          f"({m['position_pct']['mean']:.2f} %), focal "
          + ", ".join(f"{n} {c['focal_error_pct']:+.1f} %" for n, c in m["cameras"].items()))
    if "sfm" in result:
        print("sfm:", result["sfm"]["status"], result["sfm"].get("error", ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
