"""Are two sets of closed-loop bags the same run, to the last bit?

    python bench/bags_equal.py bags/reference bags/ [--names paper_1500_nmpc,...] [--json]

For every bag name in both folders: each cycle's measurement (every numeric field), reference
and command (the applied /engine/command and each controller's own), compared field by field;
execution times (ControllerStatus) and header stamps are not compared. Prints, per bag, the
cycles compared and the largest absolute difference per topic with the field it occurs in;
exits 0 when every difference is 0, 1 otherwise.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from engine_common import topics
from engine_common.bag import BagReader

TOPICS = (topics.MEASUREMENT, topics.REFERENCE, topics.COMMAND)


def numeric_fields(msg) -> dict[str, float]:
    out = {}
    for name in msg.get_fields_and_field_types():
        if name in ("header", "auth_tag"):
            continue
        v = getattr(msg, name)
        if isinstance(v, bool) or isinstance(v, str):
            out[name] = v
        elif isinstance(v, (int, float)):
            out[name] = float(v)
        else:
            try:
                out.update({f"{name}[{i}]": float(x) for i, x in enumerate(v)})
            except TypeError:
                pass
    return out


def diff(a: Path, b: Path) -> dict:
    ra, rb = BagReader(a), BagReader(b)
    names = [t for t in TOPICS if t in ra.topics and t in rb.topics]
    names += sorted(t for t in ra.topics if t.startswith("/controller/") and t in rb.topics)
    res = {}
    for t in names:
        ma, mb = ra.by_cycle(t), rb.by_cycle(t)
        cycles = sorted(set(ma) & set(mb))
        worst, where = 0.0, ""
        for c in cycles:
            fa, fb = numeric_fields(ma[c]), numeric_fields(mb[c])
            for k in fa.keys() & fb.keys():
                x, y = fa[k], fb[k]
                if isinstance(x, float) and isinstance(y, float):
                    d = 0.0 if (x == y or (math.isnan(x) and math.isnan(y))) else abs(x - y)
                else:
                    d = 0.0 if x == y else math.inf
                if d > worst:
                    worst, where = d, f"{k} at cycle {c}"
        res[t] = {"cycles": len(cycles), "only_a": len(set(ma) - set(mb)),
                  "only_b": len(set(mb) - set(ma)), "max_abs": worst, "where": where}
    return res


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("a")
    ap.add_argument("b")
    ap.add_argument("--names", default="")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    a, b = Path(args.a), Path(args.b)
    want = [n for n in args.names.split(",") if n] or sorted(
        p.name for p in a.iterdir() if (p / "metadata.yaml").exists() and (b / p.name).exists())
    report = {n: diff(a / n, b / n) for n in want}
    same = all(v["max_abs"] == 0 and not v["only_a"] and not v["only_b"]
               for r in report.values() for v in r.values())
    if args.json:
        print(json.dumps({"equal": same, "bags": report}, indent=1))
    else:
        for n, r in report.items():
            worst = max((v["max_abs"] for v in r.values()), default=0.0)
            print(f"{n}: " + ("equal" if worst == 0 else f"max abs difference {worst:.3g}"))
            for t, v in r.items():
                extra = f" ({v['where']})" if v["max_abs"] else ""
                print(f"  {t}: {v['cycles']} cycles, max |diff| {v['max_abs']:.3g}{extra}"
                      + (f", {v['only_a']} only in {a}, {v['only_b']} only in {b}"
                         if v["only_a"] or v["only_b"] else ""))
        print("every field of every cycle equal" if same else "NOT equal")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
