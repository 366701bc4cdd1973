#!/usr/bin/env python3
"""A tier's stated error against the reference, from two `sheartwin hil --report` files of
the same trace: the reference tier's and the other tier's. Per hold and channel the twin
means are compared; the stated error of a channel is the largest |tier - reference| /
|reference| over the holds, printed with the reference's standard error in the same units,
so that a difference within noise is seen as one. Writes the per-hold table as JSON.

Usage: stated_error.py REFERENCE.json TIER.json OUT.json
"""
import json
import sys

CHANNELS = {  # report key -> the tier table's channel path
    "film_thickness_m": "film_thickness_m",
    "bottom_normal_stress_pa": "normal_stress_pa.bottom",
    "bottom_shear_stress_pa": "shear_stress_pa.bottom",
    "lid_normal_stress_pa": "normal_stress_pa.top",
    "lid_shear_stress_pa": "shear_stress_pa.top",
}

ref_path, tier_path, out_path = sys.argv[1:4]
ref, tier = (json.load(open(p)) for p in (ref_path, tier_path))
assert ref["trace"] == tier["trace"], "not the same trace"
rows, worst = [], {}
for a, b in zip(ref["segments"], tier["segments"]):
    assert (a["speed_m_s"], a["load_pa"]) == (b["speed_m_s"], b["load_pa"]), "holds differ"
    for key, path in CHANNELS.items():
        r, t = a["channels"][key]["twin"], b["channels"][key]["twin"]
        if not r or not t or r.get("mean") is None or t.get("mean") is None:
            continue
        rel = (t["mean"] - r["mean"]) / abs(r["mean"])
        within = abs(t["mean"] - r["mean"]) <= 2 * (r["sem"] ** 2 + t["sem"] ** 2) ** 0.5
        rows.append({"hold": a["index"], "speed_m_s": a["speed_m_s"], "load_pa": a["load_pa"],
                     "channel": path, "reference": r["mean"], "reference_sem": r["sem"],
                     "tier": t["mean"], "tier_sem": t["sem"], "relative": rel,
                     "within_noise": within})
        worst[path] = max(worst.get(path, 0.0), abs(rel))
json.dump({"reference": ref_path, "tier": tier_path, "trace": ref["trace"],
           "holds": rows, "stated_error": worst}, open(out_path, "w"), indent=1)
for path, e in sorted(worst.items()):
    print(f"{path:<26} {e:.3f}")
