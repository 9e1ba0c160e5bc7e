#!/usr/bin/env python3
"""Paired test of equal spread (Pitman-Morgan) for one method against another, per cell.

    python3 docs/eval/credit/spread.py DIR [DIR ...] [--a METHOD] [--b METHOD] [--pool]

Reads each DIR/results.csv of `mrta eval` (completion_rate per cell, scenario, method). For
each cell, with a and b the two methods' completion on the same scenarios, the variances are
equal iff a + b and a - b are uncorrelated; r is their correlation (r < 0: a's spread is the
smaller), t = r sqrt((n - 2) / (1 - r^2)), and p its two-sided value from the normal
approximation of Student's t (n = 100 here: df 98). With --pool, the DIRs (blocks of other
scenarios of one grid, e.g. --seed 0, 1 and 2) count as one sample per cell. Standard library
only.
"""
import argparse
import collections
import csv
import math


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dirs", nargs="+")
    ap.add_argument("--a", default="sc", help="the method whose spread is tested (default sc)")
    ap.add_argument("--b", default="expert", help="the method it is tested against")
    ap.add_argument("--pool", action="store_true", help="the DIRs as one sample per cell")
    args = ap.parse_args()
    smaller = larger = 0
    groups = [args.dirs] if args.pool else [[d] for d in args.dirs]
    for dirs in groups:
        d = "+".join(dirs)
        by = collections.defaultdict(dict)
        for k, path in enumerate(dirs):
            with open(f"{path}/results.csv", newline="") as f:
                for r in csv.DictReader(f):
                    if not r["error"]:
                        key = (r["cell"], k, r["scenario"])
                        by[key][r["method"]] = float(r["completion_rate"])
        cells = collections.defaultdict(list)
        for (cell, _, _), m in by.items():
            if args.a in m and args.b in m:
                cells[cell].append((m[args.a], m[args.b]))
        for cell, v in cells.items():
            n = len(v)
            s = [x + y for x, y in v]
            e = [x - y for x, y in v]
            ms, me = sum(s) / n, sum(e) / n
            cov = sum((x - ms) * (y - me) for x, y in zip(s, e))
            vs = sum((x - ms) ** 2 for x in s)
            ve = sum((y - me) ** 2 for y in e)
            r = cov / math.sqrt(vs * ve) if vs * ve > 0 else 0.0
            t = r * math.sqrt((n - 2) / (1 - r * r)) if abs(r) < 1 else math.inf
            p = math.erfc(abs(t) / math.sqrt(2))
            sd = lambda xs: math.sqrt(sum((x - sum(xs) / n) ** 2 for x in xs) / (n - 1))
            a, b = [x for x, _ in v], [y for _, y in v]
            verdict = ""
            if p < 0.05:
                verdict = "smaller" if r < 0 else "larger"
                smaller += r < 0
                larger += r > 0
            print(f"{d} {cell}: sd {100 * sd(a):.2f} / {100 * sd(b):.2f}, r {r:+.3f}, p {p:.2g} {verdict}")
    print(f"{args.a}'s spread against {args.b}'s, p < 0.05: smaller in {smaller}, larger in {larger}")


if __name__ == "__main__":
    main()
