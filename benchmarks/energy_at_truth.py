"""The sampled energy's terms at the tracked pose, the true pose and the AR(3) prediction.

Usage: python benchmarks/energy_at_truth.py RESULT/checkpoint.pt TAKE FRAMES(comma)
Rebuilds frame t's observation exactly as the tracker does (default config, windows from the
tracked frame t-1) and prints E_opt, the keypoint term and the prior at the three poses, and how
much of the tracked pose's error lies along camera 0's viewing direction. If the truth scores
higher than the tracked pose, the energy, not the sampler, is at fault. Numbers in
benchmarks/README.md ("Why karate fails").
"""
import sys, json, numpy as np, torch
from mocap.body import BodyModel
from mocap.config import load_config
from mocap.take import Take
from mocap.track.config import TrackConfig
from mocap.track.run import key_frame_poses
from mocap.track.appearance import build_appearance
from mocap.track.tracker import Tracker
from mocap.track.partial import PartRasterizer
from mocap.energy import PoseEnergy
from mocap.energy.keypoints import keypoint_term
from mocap.energy.keypoint_offsets import offset_keypoints
torch.set_num_threads(1)
ck, path = sys.argv[1], sys.argv[2]; frames = [int(x) for x in sys.argv[3].split(",")]
cfg = load_config(TrackConfig, None, [])
take = Take.open(path, init="gt")
model = BodyModel.create(take.init["shape"]["phenotype"])
kp = key_frame_poses(take, model, [0], "gt")
app = build_appearance(model, take, kp, cfg.foreground, cfg.background, cfg.warp)
tr = Tracker(take, model, app, cfg, torch.Generator().manual_seed(0)); tr.calibrate_keypoints(kp)
fr = {f["t"]: f for f in torch.load(ck, weights_only=True)["state"]["frames"]}
gt = np.load(f"{path}/gt/motion.npz"); gi = list(gt["frame_index"])
for t in frames:
    hist = [torch.tensor(fr[s]["pose"], dtype=model.dtype) for s in range(t - 4, t)]
    start = tr.predict(hist)
    rects, size, origin = tr.frame_windows(t, hist[-1], t - 1)
    obs, cams, imgs = tr.observation(t, rects, size, origin, hist[-1])
    energy = PoseEnergy(model.faces, obs, cfg.energy)
    kpo = tr.keypoints.observation(t, cfg.keypoints.sigma * take.cameras[0].height)
    P = torch.stack([torch.tensor(fr[t]["pose"], dtype=model.dtype), torch.tensor(gt["pose"][gi.index(t)], dtype=model.dtype), start])
    eo = energy(model.vertices(P)).total
    ek = cfg.keypoints.weight * keypoint_term(offset_keypoints(model, P, tr.kp_offsets), kpo)
    pr = cfg.sampler.prior_weight * (((P - start) / tr.spreads) ** 2).mean(-1)
    err = (model(P).keypoints - model(P[1:2]).keypoints).norm(dim=-1).mean(-1) * 100
    d = (model(P).keypoints - model(P[1:2]).keypoints)  # (3, 17, 3)
    ax = cams.R[0, 2].to(d.dtype)  # camera 0's optical axis in the world
    depth = (d @ ax).abs().mean(-1) * 100
    print(t, "tracked error along camera 0's axis %.1f cm, across %.1f cm" % (depth[0], ((d[0] - (d[0] @ ax)[:, None] * ax).norm(dim=-1).mean() * 100)))
    for n, i in (("tracked", 0), ("truth", 1), ("predicted", 2)):
        print(t, f"{n:9s} err {err[i]:5.1f} cm  E_opt {eo[i]:.4f}  kp {ek[i]:.4f}  prior {pr[i]:.4f}  total {eo[i]+ek[i]+pr[i]:.4f}", flush=True)
