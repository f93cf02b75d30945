#!/usr/bin/python3
"""Runs locsim on the shipped scenarios and prints the accuracy tables of docs/accuracy.md.

Usage: deploy/accuracy_report.py [--locsim build/clients/locsim] [--runs 100] [--seed 1]
Standard library only. Each table is printed with the exact locsim command that produced it.
"""
import argparse
import json
import subprocess
import sys

PAPER1_RMSE_MM = {"odometry": "380.5", "qekf": "39.4", "cekf": "29.5", "pf:100": "~70", "pf:1000": "~30"}
PAPER1_RUNTIME_MS = {"odometry": "0.08", "qekf": "0.27", "cekf": "0.29", "pf:100": "8.6", "pf:1000": "85.4"}
PAPER2_RMS_M = {"ekf_wifi:unconstrained": "1.48", "ekf_wifi": "1.20"}


def run(locsim, scenario, filters, runs, seed, threads):
    cmd = [locsim, "run", f"tests/scenarios/{scenario}.json", "--filters", ",".join(filters),
           "--runs", str(runs), "--seed", str(seed), "--threads", str(threads), "--json"]
    out = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
    shown = " ".join(c if c != locsim else "build/clients/locsim" for c in cmd[:-1])
    return json.loads(out), shown


def ms(v, scale=1000.0, nd=1):
    return f"{v * scale:.{nd}f}"


def spread(s, scale=1000.0, nd=1):
    return f"{s['mean'] * scale:.{nd}f} ± {s['std'] * scale:.{nd}f} [{s['min'] * scale:.{nd}f}, {s['max'] * scale:.{nd}f}]"


def rfid_table(res, paper=True):
    head = ("| filter | RMSE mm, mean ± std [min, max] | paper | median mm | p95 mm | heading RMSE ° | mean NEES |"
            " in 95% bound | diverged steps | longest > 0.5 m silent, s | µs/step | paper ms/step |")
    rows = [head, "|---" * (head.count("|") - 1) + "|"]
    for name, f in res["filters"].items():
        if f["position_rmse_m"] is None:
            rows.append(f"| {name} | no run initialized |" + " - |" * (head.count("|") - 3))
            continue
        h = f.get("heading_rmse_rad")
        hs = f"{h['mean'] * 57.29577951:.2f}" if h else "-"
        rows.append("| {} | {} | {} | {} | {} | {} | {:.2f} | {:.1f}% | {:.2f}% | {:.1f} | {:.2f} | {} |".format(
            name, spread(f["position_rmse_m"]), PAPER1_RMSE_MM.get(name, "-") if paper else "-",
            ms(f["position_median_m"]["mean"]), ms(f["position_p95_m"]["mean"]), hs,
            f["mean_nees"]["mean"], 100 * f["nees_in_bound"]["mean"], 100 * f["diverged_steps_fraction"]["mean"],
            f["longest_silent_error_s"]["max"], f["step_us"]["mean"],
            PAPER1_RUNTIME_MS.get(name, "-") if paper else "-"))
    return "\n".join(rows)


def wifi_table(res):
    head = "| filter | RMS m, mean ± std [min, max] | paper (global RMS) | median m | p95 m | heading RMSE ° | mean NEES | in 95% bound | µs/step |"
    rows = [head, "|---" * (head.count("|") - 1) + "|"]
    for name, f in res["filters"].items():
        h = f.get("heading_rmse_rad")
        hs = f"{h['mean'] * 57.29577951:.2f}" if h else "-"
        rows.append("| {} | {} | {} | {:.2f} | {:.2f} | {} | {:.2f} | {:.1f}% | {:.2f} |".format(
            name, spread(f["position_rmse_m"], 1.0, 2), PAPER2_RMS_M.get(name, "-"),
            f["position_median_m"]["mean"], f["position_p95_m"]["mean"], hs,
            f["mean_nees"]["mean"], 100 * f["nees_in_bound"]["mean"], f["step_us"]["mean"]))
    return "\n".join(rows)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--locsim", default="build/clients/locsim")
    ap.add_argument("--runs", type=int, default=100)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--rfid-filters", default="odometry,qekf,cekf,cekf_ht,pf:100,pf:1000")
    ap.add_argument("--wifi-filters", default="ekf_wifi:unconstrained,ekf_wifi,ekf_wifi_mh:unconstrained,ekf_wifi_mh")
    ap.add_argument("--wifi-only", action="store_true", help="only the paper2_warehouse table")
    ap.add_argument("--rfid-only", action="store_true", help="only the RFID tables")
    ap.add_argument("--rfid-scenarios", default="paper1_reader2,paper1_reader1,labyrinth_rfid")
    a = ap.parse_args()
    rf = a.rfid_filters.split(",")
    scens = [(s, s == "paper1_reader2") for s in a.rfid_scenarios.split(",")]
    for scen, paper in (() if a.wifi_only else scens):
        res, cmd = run(a.locsim, scen, rf, a.runs, a.seed, a.threads)
        print(f"### {scen}\n\n`{cmd}`\n\n{rfid_table(res, paper)}\n")
        sys.stdout.flush()
    if a.rfid_only:
        return
    res, cmd = run(a.locsim, "paper2_warehouse", a.wifi_filters.split(","), a.runs, a.seed, a.threads)
    print(f"### paper2_warehouse\n\n`{cmd}`\n\n{wifi_table(res)}\n")
    f = res["filters"]
    for name in f:
        base = name.split(":")[0]
        if name == base and base + ":unconstrained" in f:
            u = f[base + ":unconstrained"]["position_rmse_m"]["mean"]
            c = f[name]["position_rmse_m"]["mean"]
            print(f"{name} vs {base}:unconstrained: {100 * (1 - c / u):.1f}% lower mean RMS (paper: 19%).\n")


if __name__ == "__main__":
    main()
