"""Probe: where the lifted object sits in the hand just before the fingers open, against the carry path (3D, cm).
    python docs/results/carry/spread_paste_probe/in_hand.py CHECKPOINT DATA"""
import sys, numpy as np, torch
from collect.dataset import EpisodeDataset
from vpgo.checkpoint import model_from_checkpoint
from vpgo.evaluate import select_sequences
from vpgo.carry import project, carry_points
model = model_from_checkpoint(sys.argv[1]).eval()
ds = EpisodeDataset([sys.argv[2]], "train", 2, 43, model.cfg.image_size, object_masks=True, starts="action")
chosen = select_sequences(len(ds), 300, 0).tolist()
rows, rows2 = [], []
for i in chosen:  # each window read once: the 3D miss and where the centre sits in the hand
    e, start = ds.windows[i]
    it = ds[i]
    seg = ds._segmentation(ds.episodes[e], start, start + ds.window)
    c = seg["centres"]; carried = int(np.linalg.norm(c - c[1], axis=-1).max(0).argmax())
    if not c[1:, carried, 2].max() - c[1, carried, 2] > 0.03: continue
    st = it["states"][None]; ac = it["actions"][None, 1:]
    point, grasp, hc = carry_points(st[:, 1, :3], ac, model.cfg.carry_lag, model.cfg.carry_sag)
    centred = grasp + torch.cat([it["centring"][None], torch.zeros(1, 1)], -1)
    a = ac[0, :, -1]; closed = a > 0.99; hc0 = closed.cumsum(0) > 0
    opens = torch.nonzero(hc0 & ~closed)
    o = int(opens[0]) if len(opens) else len(a) - 1
    true = c[2 + o - 1, carried] - c[1, carried]   # object displacement at the step before opening
    pred = (point[0, o - 1] - centred[0]).numpy()
    tcp_true = it["states"][2 + o - 1, :3].numpy() - point[0, o - 1].numpy()  # real TCP vs path point
    rows.append(np.r_[true - pred, tcp_true])
    centre_offset = c[1, carried, :2] - grasp[0, :2].numpy()          # object centre - grasp (true)
    est = it["centring"].numpy()                                     # the depth estimate of it (across the fingers)
    in_hand = c[2 + o - 1, carried, :2] - point[0, o - 1, :2].numpy()  # where the centre sits vs the TCP at release
    rows2.append(np.r_[centre_offset, est, in_hand])
R = np.array(rows) * 100
print(len(R), "lifted; miss before opening (cm), world x y z: median", np.median(R[:, :3], 0).round(2), "mean", R[:, :3].mean(0).round(2))
print("  |miss| xy quantiles 25/50/75/90", np.quantile(np.linalg.norm(R[:, :2], axis=1), [.25, .5, .75, .9]).round(2), " z abs quantiles", np.quantile(abs(R[:, 2]), [.25, .5, .75, .9]).round(2))
print("real TCP - path point (cm) median", np.median(R[:, 3:], 0).round(2), "xy |.| median", np.median(np.linalg.norm(R[:, 3:5], axis=1)).round(2))
Q = np.array(rows2) * 100
print("object centre - grasp (cm) |.| median", np.median(np.linalg.norm(Q[:, :2], axis=1)).round(2), "; centring estimate |.| median", np.median(np.linalg.norm(Q[:, 2:4], axis=1)).round(2))
print("centre in the hand vs TCP at release |.| quantiles 25/50/75/90", np.quantile(np.linalg.norm(Q[:, 4:6], axis=1), [.25, .5, .75, .9]).round(2))
res_est = Q[:, 4:6] - (Q[:, :2] - Q[:, 2:4])   # if the object kept (true offset - estimated centring)
print("in-hand offset minus (true centre offset - centring):", np.quantile(np.linalg.norm(res_est, axis=1), [.25, .5, .75, .9]).round(2))
print("in-hand offset minus true centre offset (rigid from the centre):", np.quantile(np.linalg.norm(Q[:, 4:6] - Q[:, :2], axis=1), [.25, .5, .75, .9]).round(2))
