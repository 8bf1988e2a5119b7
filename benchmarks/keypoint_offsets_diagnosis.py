"""Where does the keypoint term alone put the body, with and without key-frame keypoint offsets?

Usage: python benchmarks/keypoint_offsets_diagnosis.py TAKE   (a synthetic take with gt/)
At the true poses of frames 0, 10, ..., 90: the mean keypoint residual (px) without and with the
offsets fitted at frame 0, and the mean joint error (cm) of a fit of the keypoint term alone
started from the truth. Numbers in benchmarks/README.md.
"""
import sys, json
import numpy as np, torch
from mocap.take import Take
from mocap.body import BodyModel
from mocap.track.keypoints import FrameKeypoints
from mocap.energy.keypoints import keypoint_term
from mocap.energy.keypoint_offsets import fit_keypoint_offsets, offset_keypoints
torch.set_num_threads(1)
path = sys.argv[1]
frames = list(range(0, 100, 10))
take = Take.open(path, init="gt")
model = BodyModel.create(take.init["shape"]["phenotype"], dtype=torch.float64)
gt = np.load(f"{path}/gt/motion.npz"); idx = list(gt["frame_index"])
P = {f: torch.as_tensor(gt["pose"][idx.index(f)], dtype=torch.float64) for f in frames}
fk = FrameKeypoints(take)
H = take.cameras[0].height
obs = {f: fk.observation(f, 0.02 * H) for f in frames}
d = fit_keypoint_offsets(model, P[0][None], [obs[0]])
print("offsets (cm):", np.round(d.norm(dim=-1).numpy() * 100, 1).tolist())
def px_res(f, off):
    from mocap.cameras import project
    X = offset_keypoints(model, P[f][None], off)
    o = obs[f]
    uv, _ = project(X[:, None], o.K[None], o.R[None], o.t[None])
    r = (uv[0] - o.uv).norm(dim=-1)
    return float((r * (o.conf > 0)).sum() / (o.conf > 0).sum())
def kp_only_fit(f, off):
    p = P[f].clone().requires_grad_(True)
    opt = torch.optim.LBFGS([p], max_iter=100, line_search_fn="strong_wolfe")
    def cl():
        opt.zero_grad()
        e = keypoint_term(offset_keypoints(model, p[None], off), obs[f])[0] + 1e-3 * ((p - P[f]) ** 2).sum()
        e.backward(); return e
    opt.step(cl)
    with torch.no_grad():
        j0 = model(P[f][None]).joints[0]; j1 = model(p.detach()[None]).joints[0]
        return float((j1 - j0).norm(dim=-1).mean() * 100)
rows = []
for f in frames:
    r = dict(frame=f, px_raw=px_res(f, None), px_off=px_res(f, d))
    r["fit_raw_cm"] = kp_only_fit(f, None)
    r["fit_off_cm"] = kp_only_fit(f, d)
    rows.append(r); print({k: round(v, 2) for k, v in r.items()}, flush=True)
print("mean", {k: round(float(np.mean([r[k] for r in rows])), 2) for k in rows[0]})
