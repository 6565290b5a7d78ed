"""Probe: the carry path's error at the last frame of whole-action windows, its bias and when the release was.
    python docs/results/carry/spread_paste_probe/bias.py train 300 CHECKPOINT DATA"""
import sys, numpy as np, torch
from collect.dataset import EpisodeDataset
from vpgo.checkpoint import model_from_checkpoint
from vpgo.evaluate import select_sequences
from vpgo.carry import project
model = model_from_checkpoint(sys.argv[3]).eval()
split, n = sys.argv[1], int(sys.argv[2])
ds = EpisodeDataset([sys.argv[4]], split, 2, 43, model.cfg.image_size, object_masks=True, starts="action")
chosen = select_sequences(len(ds), n, 0).tolist()
E, since, lifted = [], [], []
for i in chosen:
    e, start = ds.windows[i]
    it = ds[i]
    seg = ds._segmentation(ds.episodes[e], start, start + ds.window)
    c = seg["centres"]; carried = int(np.linalg.norm(c - c[1], axis=-1).max(0).argmax())
    p = project(torch.from_numpy(c[1:, carried]).float(), model.cfg.camera); true = p[-1] - p[0]
    path = model._carry_path(it["states"][None], it["actions"][None], 2, it["centring"][None])
    E.append((path["displacement"][0, -1] - true).tolist())
    a = it["actions"][1:, -1]; closed = a > 0.99; hc = closed.cumsum(0) > 0; rel = hc & ~closed
    since.append(int(rel.sum())); lifted.append(float(c[1:, carried, 2].max() - c[1, carried, 2] > 0.03))
E = np.array(E); L = np.array(lifted) > 0; S = np.array(since)
print("windows", len(E), "lifted", L.sum())
print("lifted: mean error (x, y) px", E[L].mean(0), "median |e|", np.median(np.linalg.norm(E[L], axis=1)))
print("median e", np.median(E[L], 0))
print("steps after release at the last frame: quantiles", np.quantile(S[L], [0.1, 0.5, 0.9]))
for lo, hi in ((0, 3), (3, 8), (8, 100)):
    m = L & (S >= lo) & (S < hi)
    if m.any(): print(f"  released {lo}-{hi} steps before the end: n {m.sum()}, median |e| {np.median(np.linalg.norm(E[m], axis=1)):.2f}, mean e {E[m].mean(0)}")
print("not lifted: median |e|", np.median(np.linalg.norm(E[~L], axis=1)))
