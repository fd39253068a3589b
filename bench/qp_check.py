"""The QP solvers CasADi 3.8 offers on random QPs shaped like the NMPC's (4 variables: three
moves and a slack with a large quadratic weight; 5 NOx rows with -1 on the slack; bounds, the
slack's upper one infinite; rows' lower bounds -inf): how often each says 'success' with a bound
or row violated by more than 1e-7, and the time per call.

`python bench/qp_check.py [--qps 300] [--seed 1]`"""
from __future__ import annotations

import argparse
import timeit

import casadi as ca
import numpy as np

SOLVERS = {
    "daqp": {"error_on_fail": False},
    "qrqp": {"print_iter": False, "print_header": False, "error_on_fail": False},
    "osqp": {"osqp": {"verbose": False, "eps_abs": 1e-10, "eps_rel": 1e-10, "polish": True},
             "error_on_fail": False},
}


def main():
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--qps", type=int, default=300)
    ap.add_argument("--seed", type=int, default=1)
    a = ap.parse_args()
    rng = np.random.default_rng(a.seed)
    sp = {"h": ca.DM.ones(4, 4).sparsity(), "a": ca.DM.ones(5, 4).sparsity()}
    qps = {n: ca.conic("q_" + n, n, sp, o) for n, o in SOLVERS.items()}
    wrong = dict.fromkeys(qps, 0)
    failed = dict.fromkeys(qps, 0)
    ms = {}
    for t in range(a.qps):
        A = rng.normal(size=(6, 4))
        H = A.T @ A + np.diag([0, 0, 0, 200.0])
        g = rng.normal(size=4) * 3
        g[3] = 10 + rng.random() * 50
        Jg = rng.normal(size=(5, 4)) * 0.1
        Jg[:, 3] = -1
        gg = -np.abs(rng.normal(size=5)) * 0.1
        gg[0] = 0
        lbx = np.r_[-rng.random(3) * 5, -rng.random() * 0.1]
        ubx = np.r_[rng.random(3) * 5, np.inf]
        args = dict(h=H, g=g, a=Jg, lba=-np.inf, uba=-gg, lbx=lbx, ubx=ubx)
        for name, q in qps.items():
            x = q(**args)["x"].full().ravel()
            viol = max(np.max(gg + Jg @ x), np.max(lbx - x), np.max(x - ubx))
            if not q.stats().get("success"):
                failed[name] += 1
            elif viol > 1e-7:
                wrong[name] += 1
            if t == 0:
                ms[name] = 1e3 * min(timeit.repeat(lambda: q(**args), number=200, repeat=3)) / 200
    print(f"| QP solver | 'success' with a violation | reported failures | ms per call |\n"
          f"|---|---|---|---|")
    for name in qps:
        print(f"| {name} | {wrong[name]} of {a.qps} | {failed[name]} | {ms[name]:.3f} |")


if __name__ == "__main__":
    main()
