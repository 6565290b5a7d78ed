"""Probe: the carry path's miss at the last frame against its miss just before the fingers open, on lifted windows.
    python docs/results/carry/spread_paste_probe/miss_before_release.py CHECKPOINT DATA"""
import sys, numpy as np, torch
from collect.dataset import EpisodeDataset
from vpgo.checkpoint import model_from_checkpoint
from vpgo.evaluate import select_sequences
from vpgo.carry import project
model = model_from_checkpoint(sys.argv[1]).eval()
ds = EpisodeDataset([sys.argv[2]], "train", 2, 43, model.cfg.image_size, object_masks=True, starts="action")
chosen = select_sequences(len(ds), 300, 0).tolist()
rows = []
for i in chosen:
    e, start = ds.windows[i]
    it = ds[i]
    seg = ds._segmentation(ds.episodes[e], start, start + ds.window)
    c = seg["centres"]; carried = int(np.linalg.norm(c - c[1], axis=-1).max(0).argmax())
    if not c[1:, carried, 2].max() - c[1, carried, 2] > 0.03: continue
    p = project(torch.from_numpy(c[1:, carried]).float(), model.cfg.camera); true = p[1:] - p[0]
    path = model._carry_path(it["states"][None], it["actions"][None], 2, it["centring"][None])
    err = (path["displacement"][0] - true).norm(dim=-1)
    a = it["actions"][1:, -1]; closed = a > 0.99; hc = closed.cumsum(0) > 0
    opens = torch.nonzero(hc & ~closed)
    o = int(opens[0]) if len(opens) else len(a) - 1
    z = c[1:, carried, 2]
    rows.append((float(err[o - 1]), float(err[-1]), float(z[o]), float(z[-1]), float(np.linalg.norm(c[-1, carried, :2] - c[1 + o, carried, :2]) * 100)))
R = np.array(rows)
print(len(R), "lifted train windows")
print("error just before opening px: quantiles 10/25/50/75/90", np.quantile(R[:, 0], [.1, .25, .5, .75, .9]).round(2))
print("error at the last frame px:   ", np.quantile(R[:, 1], [.1, .25, .5, .75, .9]).round(2))
print("corr", np.corrcoef(R[:, 0], R[:, 1])[0, 1])
print("object xy travel after opening cm:", np.quantile(R[:, 4], [.1, .25, .5, .75, .9]).round(2))
print("release height above rest (cm):", np.quantile((R[:, 2] - R[:, 3]) * 100, [.1, .25, .5, .75, .9]).round(2))
big = R[:, 1] > np.quantile(R[:, 1], 0.75)
print("worst quarter: before-opening error median", np.median(R[big, 0]), "travel after opening", np.median(R[big, 4]), "drop height", np.median(R[big, 2] - R[big, 3]) * 100)
print("best 3 quarters: ", np.median(R[~big, 0]), np.median(R[~big, 4]), np.median(R[~big, 2] - R[~big, 3]) * 100)
