import os; os.environ.setdefault("MUJOCO_GL","egl")
import numpy as np, torch
from collect.dataset import EpisodeDataset
ds = EpisodeDataset(["/work/data/first500"], "train", 2, 43, (48,64), object_flow=True, starts="action")
X, Y = [], []
rng = np.random.default_rng(0)
for i in rng.choice(len(ds), 300, replace=False):
    it = ds[int(i)]
    f = it["object_flow"]  # (T-1,2,H,W)
    n = f.norm(dim=1)
    for t in range(f.shape[0]):
        m = n[t] > 1.0
        if m.sum() >= 5:
            Y.append(f[t][:, m].mean(1).numpy()); X.append(np.r_[it["actions"][t].numpy(), it["states"][t].numpy()])
X, Y = np.array(X), np.array(Y)
print(len(X), "steps with a carried object; mean |flow|", np.linalg.norm(Y,axis=1).mean())
for name, cols in (("action", slice(0,5)), ("action+state", slice(None))):
    A = np.c_[X[:, cols], np.ones(len(X))]
    coef, *_ = np.linalg.lstsq(A, Y, rcond=None)
    r = Y - A @ coef
    print(name, "residual |flow| px", np.linalg.norm(r,axis=1).mean(), "R2", 1 - (r**2).sum()/((Y-Y.mean(0))**2).sum())
