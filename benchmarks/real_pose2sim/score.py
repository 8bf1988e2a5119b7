"""Held-out-view check of a pose2sim-single result on all four cameras (mocap.evaluate.heldout).

Usage: python score.py RESULT_DIR PNG_DIR OUT.json TRACKED_CAMS(comma) SCORE_WIDTH
"""
import json, sys, time, warnings
from pathlib import Path
import cv2, numpy as np, torch
from mocap.cameras import import_calibration
from mocap.evaluate.heldout import evaluate_view, render_mask
from mocap.init.keypoints import KeypointDetector
from mocap.results.overlays import draw_overlay, face_ids_painter, face_shading, mesh_orientation, joint_parents, ZNEAR

D = Path("/work/shared/data/real/pose2sim-single")
res = Path(sys.argv[1]); outpng = Path(sys.argv[2]); outjson = Path(sys.argv[3])
tracked = sys.argv[4].split(","); width = int(sys.argv[5])
m = np.load(res / "motion.npz")
kp = m["keypoints_coco17"].astype(np.float64); verts = m["vertices"].astype(np.float64)
faces = m["faces"].astype(np.int64); joints = m["joints"].astype(np.float64); fidx = m["frame_index"]
T = len(fidx); keep_rows = sorted({0, T // 2, T - 1})
with warnings.catch_warnings(record=True) as wl:
    warnings.simplefilter("always")
    cs = import_calibration(D / "Calib.qca.txt")  # probes the videos next to it: real sizes, fps
cal_warnings = [str(w.message) for w in wl]
parents = joint_parents()
out = {"views": {}}
outpng.mkdir(parents=True, exist_ok=True)
with KeypointDetector(segmentation=True) as det:
    for name in ["cam01", "cam02", "cam03", "cam04"]:
        t0 = time.time()
        r = evaluate_view(cs[name], D / f"{name}.mp4", kp, fidx, verts, faces, width=width, detector=det, keep=keep_rows)
        cam = r.pop("cam"); kept = r.pop("kept")
        r["role"] = "tracked" if name in tracked else "held-out"; r["seconds"] = round(time.time() - t0, 1)
        out["views"][name] = r
        print(name, r["role"], {k: v for k, v in r.items() if k.startswith("mean")}, r["seconds"], "s", flush=True)
        for row, k in kept.items():
            v = verts[row]; vf = int(fidx[row])
            R, t = cam.pose_at(vf); xc = v @ R.numpy().T + t.numpy()
            front, shade = face_shading(xc, faces, mesh_orientation(v, faces))
            uv, depth = cam.project(torch.from_numpy(v), frame=vf)
            ids = face_ids_painter(uv.numpy(), depth.numpy(), faces, front, (cam.height, cam.width))
            juv, jd = cam.project(torch.from_numpy(joints[row]), frame=vf)
            img = draw_overlay(k["bgr"], ids, shade, juv.numpy(), jd.numpy() > ZNEAR, parents)
            # MediaPipe detections (confident) in magenta, tracked COCO-17 projections in green, lines between
            for (a, c, p) in zip(k["det_uv"], k["det_conf"], k["pred_uv"]):
                if c >= 0.5:
                    cv2.line(img, tuple(np.round(a).astype(int)), tuple(np.round(p).astype(int)), (0, 0, 255), 1, cv2.LINE_AA)
                    cv2.circle(img, tuple(np.round(a).astype(int)), 4, (255, 0, 255), -1, cv2.LINE_AA)
                cv2.circle(img, tuple(np.round(p).astype(int)), 3, (0, 255, 0), -1, cv2.LINE_AA)
            cv2.putText(img, f"{name} ({r['role']}) frame {vf}", (10, 30), cv2.FONT_HERSHEY_SIMPLEX, 0.8, (255, 255, 255), 2, cv2.LINE_AA)
            # crop around the person (mask bbox + margin), then downscale to <= 600 px tall
            ys, xs = np.nonzero((k["mask"] > 0.5) | (ids >= 0)) if k["mask"] is not None else (None, None)
            if ys is not None and ys.size:
                mgn = 60; y0, y1 = max(0, ys.min() - mgn), min(img.shape[0], ys.max() + mgn)
                x0, x1 = max(0, xs.min() - mgn), min(img.shape[1], xs.max() + mgn)
                img = img[y0:y1, x0:x1]
            s = min(1.0, 480 / img.shape[0]); img = cv2.resize(img, None, fx=s, fy=s, interpolation=cv2.INTER_AREA)
            cv2.imwrite(str(outpng / f"{name}_{r['role']}_f{vf:03d}.png"), img, [cv2.IMWRITE_PNG_COMPRESSION, 9])
out["calibration_warnings"] = cal_warnings
outjson.write_text(json.dumps(out, indent=1))
