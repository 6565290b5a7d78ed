import json, sys, numpy as np
from scipy.stats import spearmanr
for f in sys.argv[1:]:
    rows = [json.loads(l) for l in open(f)]
    by = {}
    for r in rows: by.setdefault(r["seed"], []).append(r)
    keys = [k for k in rows[0] if k.startswith(("l1_", "l2_", "orig", "real"))]
    print(f, len(by), "tasks; same theta on", sum(c[0]["same_theta"] for c in by.values()),
          "; centre", sum(sorted(c, key=lambda r: r["candidate"])[0]["success"] for c in by.values()))
    for k in keys:
        for w in (0, 1):
            wins, rho = 0, []
            for c in by.values():
                c = sorted(c, key=lambda r: r["candidate"])
                p = np.array([x[k] for x in c]); th = np.array([x["theta"] for x in c])
                d = (((th[:, :4] - th[0, :4]) / 0.1) ** 2).sum(1)
                o = p + w * np.median(p) * d
                wins += c[int(np.argmin(o))]["success"]
                rho.append(spearmanr(o, [max(x["moved_object_error"], x["max_other_error"]) for x in c]).statistic)
            print(f"  {k:16s} prior {w}: {wins:2d}/{len(by)}  rho {np.nanmean(rho):+.2f}")
