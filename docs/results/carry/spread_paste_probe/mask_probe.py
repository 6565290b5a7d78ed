"""Probe, not product: what the output paste would score with other masks, no retraining.

Run from a checkout of commit 5a761f5 (the Gaussian paste it patches), the shipped weights:
    python docs/results/carry/spread_paste_probe/mask_probe.py val 48 shipped,segsoft:2,disccolour:6:0.4:2 DATA
Variants: ``shipped``; ``seg[:blur]`` the carried object's segmentation at the last context
frame; ``segsoft:s`` it and its pixels spread over s px; ``gauss:r`` a Gaussian window of r px;
``disc:R:s``, ``colour:R:tau:s``, ``disccolour:R:tau:s`` masks from the frame alone; suffixes
``@truth`` (moved by the object's true displacement), ``@noisyS`` (the true displacement missed
by a random offset of S px sd per window, seed NOISE_SEED), ``!g1`` (held gate 1), ``!held`` (the
paste only where the object was lifted), ``!gate`` (the held gate 0 where it was not). Prints PSNR at the last frame (arrived, left, object) and over
all frames (whole), rollouts from the prior's mean."""
import sys, json
import numpy as np, torch, torch.nn.functional as F
from collect.dataset import EpisodeDataset
from vpgo.carry import project, shift, window
from vpgo.checkpoint import model_from_checkpoint, resolve_checkpoint
from vpgo.evaluate import select_sequences
from vpgo.metrics import masked_psnr, psnr
from vpgo.model import VPGO

split, n = sys.argv[1], int(sys.argv[2])
variants = sys.argv[3].split(",")
model = model_from_checkpoint(resolve_checkpoint(None)).eval()
ctx, horizon = 2, 43
ds = EpisodeDataset([sys.argv[4]], split, ctx, horizon, model.cfg.image_size, object_masks=True, starts="action")
chosen = select_sequences(len(ds), n, 0).tolist()

def blur(m, s):
    if s <= 0: return m
    k = int(3 * s) * 2 + 1
    x = torch.arange(k) - k // 2
    g = torch.exp(-x.float() ** 2 / (2 * s * s)); g = g / g.sum()
    b, c = m.shape[:2]
    m = m.reshape(b * c, 1, *m.shape[2:])
    m = F.conv2d(m, g.view(1, 1, 1, k), padding=(0, k // 2))
    return F.conv2d(m, g.view(1, 1, k, 1), padding=(k // 2, 0)).view(b, c, *m.shape[2:])

MASK = {}
GEN = torch.Generator().manual_seed(int(__import__('os').environ.get('NOISE_SEED', '0')))
def sample(image, xy):
    h, w = image.shape[-2:]
    grid = torch.stack([xy[:, 0] / w * 2 - 1, xy[:, 1] / h * 2 - 1], -1)[:, None, None]
    return F.grid_sample(image.expand(len(xy), -1, -1, -1), grid, align_corners=False)[:, :, 0, 0]
orig = VPGO._pasted
def pasted(self, frame, h, last_frame, path, index):
    v = MASK["variant"]
    gate_one = v.endswith("!g1")
    v = v.removesuffix("!g1")
    if index == 42 and v != "shipped": MASK.setdefault("gates", []).extend(self.decoder.held_gate(h).flatten().tolist())
    if v == "shipped" or path is None:
        return orig(self, frame, h, last_frame, path, index)
    disp = path["displacement"][:, index]
    src = MASK["src"]
    if "@noisy" in v:  # the true displacement, missed by a fixed random offset per window
        v, _, sd = v.partition("@noisy")
        disp = MASK["true_shift"][:, index] + float(sd) * MASK["noise"]
    if v.endswith("@truth"):
        disp = MASK["true_shift"][:, index]
        v = v[:-6]
    kind, _, arg = v.partition(":")
    if kind == "disccolour":
        radius, tau, arg = (float(x) for x in arg.split(":"))
        source = path["position"][:, 0] - path["displacement"][:, 0]
        ref = sample(last_frame, source)
        close = torch.exp(-((last_frame - ref[..., None, None]) ** 2).sum(1, keepdim=True) / (2 * tau ** 2))
        src = close * (window(source, frame.shape[-2:], radius) > np.exp(-0.5)).float()
        kind = "segsoft"
    if kind == "colour":  # the mask from the colour at the path's source, within R px of it
        radius, tau, arg = (float(x) for x in arg.split(":"))
        source = path["position"][:, 0] - path["displacement"][:, 0]
        ref = sample(last_frame, source)
        close = torch.exp(-((last_frame - ref[..., None, None]) ** 2).sum(1, keepdim=True) / (2 * tau ** 2))
        src = close * window(source, frame.shape[-2:], radius)
        kind = "segsoft"
    if kind == "disc":  # a disc of radius R px at the path's source
        radius, arg = (float(x) for x in arg.split(":"))
        source = path["position"][:, 0] - path["displacement"][:, 0]
        src = (window(source, frame.shape[-2:], radius) > np.exp(-0.5)).float()
        kind = "segsoft"
    if kind == "seg":
        near = shift(blur(src, float(arg or 0)), disp)
    elif kind == "segmax":  # the object's mask or the shipped window
        near = torch.maximum(shift(blur(src, 0.0), disp), window(path["position"][:, index], frame.shape[-2:], float(arg)))
    elif kind == "segsoft":  # the paste spread over shifts ~ N(0, s^2): blurred mask and premultiplied pixels
        s = float(arg)
        m = blur(src, s)
        content = blur(src * last_frame, s) / m.clamp(min=1e-3)
        g = path["carrying"][:, index, None, None, None] * (1.0 if gate_one else self.decoder.held_gate(h))
        near = shift(m, disp) * g
        return frame + near * (shift(content, disp) - frame)
    elif kind == "gauss":  # the shipped window at another radius
        near = window(path["position"][:, index], frame.shape[-2:], float(arg))
    elif kind == "seggauss":  # object mask within a wide window at the carry point
        near = shift(src, disp) * window(path["position"][:, index], frame.shape[-2:], float(arg))
    near = near * path["carrying"][:, index, None, None, None] * self.decoder.held_gate(h)
    return frame + near * (shift(last_frame, disp) - frame)
def pasted_outer(self, frame, h, last_frame, path, index):
    v = MASK["variant"]
    if v.startswith("bg"):  # after release, the last context frame (the still scene) under the landing place first
        head, _, rest = v.partition("|")
        radius = float(head[2:])
        r = MASK["released"][:, index, None, None, None].to(frame)
        near = window(path["position"][:, index], frame.shape[-2:], radius) * r
        frame = frame + near * (last_frame - frame)
        MASK["variant"] = rest
        out = pasted(self, frame, h, last_frame, path, index)
        MASK["variant"] = v
        return out
    if v.startswith("after:"):  # the shipped window until the fingers open, the variant after
        MASK["variant"] = v[6:]
        out = pasted(self, frame, h, last_frame, path, index)
        MASK["variant"] = "shipped"
        held = pasted(self, frame, h, last_frame, path, index)
        MASK["variant"] = v
        r = MASK["released"][:, index, None, None, None].to(frame)
        return held + r * (out - held)
    if v.endswith("!held"):
        MASK["variant"] = v.removesuffix("!held")
        out = pasted(self, frame, h, last_frame, path, index)
        MASK["variant"] = v
        lifted = MASK["lifted"][:, None, None, None].to(frame)
        return frame + lifted * (out - frame)
    return pasted(self, frame, h, last_frame, path, index)
VPGO._pasted = pasted_outer
import vpgo.model as vm
_gate = vm.Decoder.held_gate
def held_gate(self, h):
    g = _gate(self, h)
    if MASK.get("oracle_gate"):
        g = g * MASK["lifted"].repeat_interleave(len(g) // len(MASK["lifted"]))[:, None, None, None].to(g)
    return g
vm.Decoder.held_gate = held_gate

scores = {v: {"arrived": [], "left": [], "object": [], "whole": []} for v in variants}
with torch.no_grad():
    for k in range(0, len(chosen), 8):
        idx = chosen[k:k + 8]
        items = [ds[i] for i in idx]
        srcs, shifts, lifts = [], [], []
        for i in idx:
            e, start = ds.windows[i]
            seg = ds._segmentation(ds.episodes[e], start, start + ds.window)
            c = seg["centres"]
            carried = int(np.linalg.norm(c - c[ctx - 1], axis=-1).max(0).argmax())
            p = project(torch.from_numpy(c[ctx - 1:, carried]).float(), model.cfg.camera)
            shifts.append(p[1:] - p[0])
            lifts.append(float(c[ctx - 1:, carried, 2].max() - c[ctx - 1, carried, 2] > 0.03))
            srcs.append(torch.from_numpy(seg["segmentation"][ctx - 1] == carried + 1).float()[None])
        MASK["src"] = torch.stack(srcs)
        MASK["true_shift"] = torch.stack(shifts)
        grip = torch.stack([ds[i]["actions"][ctx - 1:, -1] for i in idx]) > 0.99
        MASK["released"] = ((grip.cumsum(1) > 0) & ~grip).cumsum(1) > 0
        MASK["noise"] = torch.randn(len(idx), 2, generator=GEN)
        MASK["lifted"] = torch.tensor(lifts)
        b = {key: torch.stack([it[key] for it in items]) for key in items[0]}
        truth = b["images"][:, -1]
        arrived = b["arrived_mask"][:, -1]; left = b["object_mask"][:, -1] & ~arrived
        for v in variants:
            MASK["oracle_gate"] = v.endswith("!gate")
            v = v.removesuffix("!gate")
            MASK["variant"] = v
            torch.manual_seed(0)
            out = model.predict(b["images"][:, :ctx], b["actions"], 1, b["states"][:, :ctx], temperature=0.0,
                                centring=b["centring"])[:, 0]
            v = v + ("!gate" if MASK["oracle_gate"] else "")
            scores[v].setdefault("lifted", []).extend(MASK["lifted"].tolist())
            scores[v]["arrived"] += masked_psnr(out[:, -1], truth, arrived).tolist()
            scores[v]["left"] += masked_psnr(out[:, -1], truth, left).tolist()
            scores[v]["object"] += masked_psnr(out[:, -1], truth, b["object_mask"][:, -1]).tolist()
            scores[v]["whole"] += psnr(out.flatten(0, 1), b["images"][:, ctx:].flatten(0, 1)).view(len(idx), -1).mean(1).tolist()
        print(k, flush=True)
print("gates at the last frame: quantiles", np.quantile(MASK["gates"], [0.1, 0.25, 0.5, 0.75, 0.9]))
for v, sc in scores.items():
    L = np.array(sc["lifted"]) > 0; A = np.array(sc["arrived"])
    print(v, "lifted", L.sum(), "of", len(L), "arrived lifted %.2f not %.2f" % (np.nanmean(A[L]), np.nanmean(A[~L])))
for v, sc in scores.items():
    L = np.array(sc["lifted"]) > 0; A = np.array(sc["arrived"])
    print(v, "lifted", L.sum(), "of", len(L), "arrived lifted %.2f not %.2f" % (np.nanmean(A[L]), np.nanmean(A[~L])))
res = {v: {r: float(np.nanmean(x)) for r, x in s.items()} for v, s in scores.items()}
for v, r in res.items():
    print(f"{v:16s} " + "  ".join(f"{k} {x:5.2f}" for k, x in r.items()))
print(json.dumps(res, indent=1))
