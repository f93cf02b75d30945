#!/usr/bin/python3
"""Robustness sweep of the RFID vehicle filters (issue 9 §2, docs/accuracy.md "Robustness sweep").

Starts from tests/scenarios/paper1_reader2.json and varies one condition at a time: speed up to
1.5 m/s, tag pitch 0.15-0.5 m, reader radius 0.05-0.2 m, rectangular readers, antenna offsets
and rotations, missed reads up to 30 %, read delays up to 60 ms, and odometry noisier than the
filters' model. Every variant runs every filter over RUNS seeds with `locsim run --json` and is
checked for what no filter may do anywhere in the sweep:
  - crash (locsim exit code), an Apply error, or a NaN/infinite figure;
  - diverge silently: more than --silent-s seconds with the position error above 0.5 m while the
    filter reports `tracking` (the evaluator's `longest_silent_error_s`, worst run).
Prints a Markdown table per variant group (position RMSE in mm, share of steps inside the 95 %
NEES bound, worst silent divergence) and the list of violations; exits 1 if any filter crashed,
failed to apply an event or produced a non-finite figure (silent divergences are reported, and
fail only with --strict).

Usage: deploy/accuracy_sweep.py [--locsim build/clients/locsim] [--runs 5] [--seed 1]
                                [--filters qekf,cekf,cekf_ht,cekf_pass,cekf_mh,pf:100,pf:1000] [--only 'NAME|...']
Standard library only.
"""
import argparse
import copy
import json
import math
import os
import subprocess
import sys
import tempfile

BASE = "tests/scenarios/paper1_reader2.json"
AREA_X, AREA_Y = 6.0, 10.0  # the base grid: 24 cols x 40 rows at 0.25 m


def set_speed(v):
    def f(s):
        s["trajectory"]["speed"] = v
        s["trajectory"]["accel"] = max(s["trajectory"]["accel"], v)  # reach it on a 3 m leg
    return f


def set_pitch(p):
    def f(s):
        g = s["map"]["tag_grids"][0]
        g["pitch"] = p
        g["cols"] = int(math.ceil(AREA_X / p))
        g["rows"] = int(math.ceil(AREA_Y / p))
    return f


def set_reader(**kw):
    """Changes the reader for the truth and the filters alike (a calibrated geometry)."""
    def f(s):
        r = s["device"]["reader"]
        for k, v in kw.items():
            if k in ("x", "y", "phi_deg"):
                r["antenna"][k] = v
            else:
                r[k] = v
    return f


def set_rfid(**kw):
    def f(s):
        s["sensors"]["rfid"].update(kw)
    return f


def worse_odometry(factor):
    """The true odometry noise `factor` times the filters' model (device.odometry_noise)."""
    def f(s):
        alpha = s["device"]["odometry_noise"]["alpha"]
        s["sensors"]["odometry"]["alpha"] = [[factor * a for a in row] for row in alpha]
    return f


# (group, name, change); the base scenario is the first row of every group.
VARIANTS = [
    ("speed", "0.5 m/s", set_speed(0.5)),
    ("speed", "1.0 m/s", set_speed(1.0)),
    ("speed", "1.5 m/s", set_speed(1.5)),
    ("tag pitch", "0.15 m", set_pitch(0.15)),
    ("tag pitch", "0.35 m", set_pitch(0.35)),
    ("tag pitch", "0.5 m", set_pitch(0.5)),
    ("reader", "radius 0.05 m", set_reader(radius=0.05)),
    ("reader", "radius 0.15 m", set_reader(radius=0.15)),
    ("reader", "radius 0.2 m", set_reader(radius=0.2)),
    ("reader", "rectangle 0.2 x 0.1 m", set_reader(shape="rectangle", width=0.2, height=0.1)),
    ("reader", "rectangle 0.3 x 0.1 m, rotated 30 deg", set_reader(shape="rectangle", width=0.3, height=0.1, phi_deg=30)),
    ("antenna", "offset (0.3, 0.1) m", set_reader(x=0.3, y=0.1)),
    ("antenna", "offset (-0.5, 0.2) m, rotated 90 deg", set_reader(x=-0.5, y=0.2, phi_deg=90)),
    ("missed reads", "10 %", set_rfid(miss_probability=0.1)),
    ("missed reads", "20 %", set_rfid(miss_probability=0.2)),
    ("missed reads", "30 %", set_rfid(miss_probability=0.3)),
    ("read delay", "30-60 ms", set_rfid(delay_s=[0.03, 0.06])),
    ("read delay", "0-60 ms", set_rfid(delay_s=[0.0, 0.06])),
    ("odometry worse than the model", "2x noise", worse_odometry(2.0)),
    ("odometry worse than the model", "4x noise", worse_odometry(4.0)),
]


def finite_tree(x):
    if isinstance(x, dict):
        return all(finite_tree(v) for v in x.values())
    if isinstance(x, list):
        return all(finite_tree(v) for v in x)
    if isinstance(x, float):
        return math.isfinite(x)
    return True


def run(locsim, path, filters, runs, seed):
    cmd = [locsim, "run", path, "--filters", ",".join(filters), "--runs", str(runs), "--seed", str(seed),
           "--threads", str(os.cpu_count() or 1), "--json"]
    p = subprocess.run(cmd, capture_output=True, text=True)
    if p.returncode != 0:
        return None, f"locsim exit {p.returncode}: {p.stderr.strip()[-300:]}"
    try:
        return json.loads(p.stdout), ""
    except json.JSONDecodeError as e:  # a NaN printed as `nan` is not JSON either
        return None, f"output is not JSON ({e})"


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--locsim", default="build/clients/locsim")
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--filters", default="qekf,cekf,cekf_ht,cekf_pass,cekf_mh,pf:100,pf:1000")
    ap.add_argument("--only", default="", help="variant names separated by '|' (default: all)")
    ap.add_argument("--silent-s", type=float, default=5.0, help="longest tolerated silent divergence, s")
    ap.add_argument("--strict", action="store_true", help="exit 1 on a silent divergence too")
    args = ap.parse_args()
    filters = args.filters.split(",")
    base = json.load(open(BASE))
    only = set(x.strip() for x in args.only.split("|") if x.strip())
    unknown = only - set(v[1] for v in VARIANTS)
    if unknown:
        sys.exit(f"accuracy_sweep: unknown variant(s) {sorted(unknown)}; known: {[v[1] for v in VARIANTS]}")
    variants = [v for v in VARIANTS if not only or v[1] in only]

    failures, silent = [], []
    rows = {}  # group -> list of (name, result)
    with tempfile.TemporaryDirectory(prefix="locd_sweep_") as tmp:
        for group, name, change in [("base", "paper1_reader2", lambda s: None)] + variants:
            s = copy.deepcopy(base)
            change(s)
            s["name"] = f"sweep: {name}"
            path = os.path.join(tmp, "scenario.json")
            json.dump(s, open(path, "w"))
            res, err = run(args.locsim, path, filters, args.runs, args.seed)
            if res is None:
                failures.append(f"{name}: {err}")
                rows.setdefault(group, []).append((name, None))
                continue
            for f in filters:
                r = res["filters"].get(f)
                if r is None:
                    failures.append(f"{name} / {f}: no result")
                    continue
                if r.get("apply_errors", 0):
                    failures.append(f"{name} / {f}: {r['apply_errors']} events failed to apply")
                if not finite_tree(r):
                    failures.append(f"{name} / {f}: a non-finite figure")
                worst = r["longest_silent_error_s"]["max"]
                if worst > args.silent_s:
                    silent.append(f"{name} / {f}: {worst:.1f} s more than 0.5 m off while `tracking` (worst of {args.runs} runs)")
            rows.setdefault(group, []).append((name, res))

    print(f"# Robustness sweep: {BASE} one condition at a time, {args.runs} runs (seeds {args.seed}-"
          f"{args.seed + args.runs - 1}), filters {', '.join(filters)}")
    print()
    print("Cell: position RMSE mm (mean over runs) / % of steps inside the 95 % NEES bound / worst silent "
          "divergence s (error > 0.5 m while `tracking`); `—` = the filter never initialized.")
    base_row = rows["base"][0]
    for group in [g for g in dict.fromkeys(v[0] for v in variants)]:
        print()
        print(f"## {group}")
        print()
        print("| variant | " + " | ".join(filters) + " |")
        print("|---|" + "---|" * len(filters))
        for name, res in [base_row] + rows[group]:
            cells = []
            for f in filters:
                r = res["filters"].get(f) if res else None
                if r is None:
                    cells.append("**crash**")
                elif r["initialized_runs"] == 0:
                    cells.append("—")
                else:
                    cells.append(f"{1000 * r['position_rmse_m']['mean']:.1f} / {100 * r['nees_in_bound']['mean']:.0f} / "
                                 f"{r['longest_silent_error_s']['max']:.1f}")
            print(f"| {name} | " + " | ".join(cells) + " |")
    print()
    print(f"Crashes, apply errors, non-finite figures: {len(failures)}")
    for x in failures:
        print(f"- {x}")
    print(f"Silent divergences (> {args.silent_s:g} s): {len(silent)}")
    for x in silent:
        print(f"- {x}")
    sys.exit(1 if failures or (args.strict and silent) else 0)


if __name__ == "__main__":
    main()
