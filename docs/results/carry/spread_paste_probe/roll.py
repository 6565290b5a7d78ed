"""Probe: is the dropped object's roll predictable (gripper velocity at release, heap slope under it)?
    python docs/results/carry/spread_paste_probe/roll.py train 400 DATA"""
import sys, numpy as np, torch
from collect.dataset import EpisodeDataset
from collect.episode_file import open_episode, read_camera
from sim.camera import pixel_points
from vpgo.carry import camera_numbers, carry_path, project, tcp_path, CLOSED
split, n = sys.argv[1], int(sys.argv[2])
ds = EpisodeDataset([sys.argv[3]], split, 2, 10, starts="action")
first = {}
for e, s in ds.windows: first.setdefault(e, s)
R = []
for e, start in list(first.items())[:n]:
    path = ds.episodes[e].path
    with open_episode(path) as f:
        if not f["misc/grasps/success"][0]: continue
        cam = camera_numbers(*read_camera(f, path, ds.image_size))
        last = start + 1
        states = torch.from_numpy(f["env/state"][last:]).float()
        actions = torch.from_numpy(f["policy/actions"][last:]).float()
        objects = torch.from_numpy(f["misc/object_positions"][last:]).float()
        intr, pos, rot = read_camera(f, path, (48, 64)); depth = f["env/cam0_depth"][last]
    pts = pixel_points(depth, intr, pos, rot).reshape(-1, 3)
    carried = int((objects - objects[0]).norm(dim=-1).amax(0).argmax())
    tcp = tcp_path(states[:1, :3], actions[None])[0]
    closed = actions[:, -1] > CLOSED
    hc = closed.cumsum(0) > 0
    opens = torch.nonzero(hc & ~closed)
    if not len(opens): continue
    o = int(opens[0])
    commanded = states[0, :3] + actions[:, :3].cumsum(0)
    true_tcp = states[1:, :3]
    rest = objects[-1, carried]
    p = carry_path(states[:1, :3], actions[None], cam)
    dz = p["point"][0, -1, 2]
    def px(xy):
        a = project(torch.cat([xy, dz.view(1)])[None], cam)[0]; b = project(rest[None], cam)[0]
        return float((a - b).norm())
    row = {"open": px(tcp[o, :2])}
    for k in (1, 2, 3, 5):
        row[f"tcp+{k}"] = px(tcp[min(o + k, len(tcp) - 1), :2])
    row["cmd"] = px(commanded[o, :2]); row["truetcp"] = px(true_tcp[o, :2])
    row["truetcp+2"] = px(true_tcp[min(o + 2, len(tcp) - 1), :2])
    row["final_tcp"] = px(tcp[-1, :2])
    row["roll"] = (rest[:2] - tcp[o, :2]).tolist(); row["vel"] = (tcp[o, :2] - tcp[o - 1, :2]).tolist()
    row["drop"] = tcp[o, :2].tolist()
    for rad in (0.03, 0.05, 0.08):
        d = np.linalg.norm(pts[:, :2] - tcp[o, :2].numpy(), axis=1)
        sel = (d < rad) & (pts[:, 2] < 0.35)
        A = np.c_[pts[sel, :2] - tcp[o, :2].numpy(), np.ones(sel.sum())]
        coef = np.linalg.lstsq(A, pts[sel, 2], rcond=None)[0] if sel.sum() > 5 else np.zeros(3)
        row[f"down{rad}"] = (-coef[:2]).tolist()
    R.append(row)
print(len(R))
for k in R[0]:
    if not isinstance(R[0][k], list): print(k, np.median([r[k] for r in R]))
roll = np.array([r["roll"] for r in R]); vel = np.array([r["vel"] for r in R]); drop = np.array([r["drop"] for r in R])
print("roll mean", roll.mean(0), "median |roll|", np.median(np.linalg.norm(roll, axis=1)), "vel median", np.median(np.linalg.norm(vel, axis=1)))
for name, X in (("vel", vel), ("drop", drop)):
    for ax in range(2):
        print(name, ax, "corr with roll", np.corrcoef(X[:, ax], roll[:, ax])[0, 1])

for rad in (0.03, 0.05, 0.08):
    X = np.array([r[f"down{rad}"] for r in R])
    print("downhill", rad, [np.corrcoef(X[:, ax], roll[:, ax])[0, 1] for ax in range(2)],
          "slope median", np.median(np.linalg.norm(X, axis=1)))
    # best scalar gain g: roll ~ g * downhill
    g = (X * roll).sum() / (X * X).sum()
    print("   gain", g, "residual median cm", np.median(np.linalg.norm(roll - g * X, axis=1)) * 100, "vs", np.median(np.linalg.norm(roll, axis=1)) * 100)
