#!/usr/bin/env python3
"""Where an RFID filter's error comes from, from one recorded run (docs/accuracy.md, cekf_mh).

Takes the event log of `locsim record` (with its truth lines) and the pose files of
`locsim replay --poses` for one or more filters over that log, and prints per filter:
  - the position RMSE over the scored truth lines, and split by the time since the filter's
    first pose that was not `initializing` ([0, 2) s, [2, 10) s, [10, 30) s, >= 30 s), with
    each window's share of the squared error;
  - "inside unread": the share of read cycles after which the estimate's antenna lies inside
    the detection circle of a tag that this cycle did not read (the information of tags that
    are not read, which a particle filter uses and the CEKF family does not), and how deep.

  locsim record tests/scenarios/labyrinth_rfid.json --seed 1 --out /tmp/log1.jsonl
  locsim replay /tmp/log1.jsonl --scenario tests/scenarios/labyrinth_rfid.json \\
      --filter cekf_mh --poses /tmp/p_mh.jsonl
  locsim replay ... --filter pf:1000 --poses /tmp/p_pf.jsonl
  deploy/rfid_trace_analysis.py tests/scenarios/labyrinth_rfid.json /tmp/log1.jsonl \\
      cekf_mh=/tmp/p_mh.jsonl pf1000=/tmp/p_pf.jsonl

Circular detection regions and tag grids / explicit tags of the scenario's map only (what the
shipped RFID scenarios use). Plain Python 3, no modules beyond the standard library.
"""
import bisect
import json
import math
import sys

WINDOWS = [(0, 2), (2, 10), (10, 30), (30, math.inf)]


def tags_of(scenario):
    m = scenario.get("map", {})
    tags = {}
    for g in m.get("tag_grids", []):
        ox, oy = g.get("origin", [0, 0])
        for r in range(g["rows"]):
            for c in range(g["cols"]):
                tags[f'{g["id_prefix"]}{r}-{c}'] = (ox + c * g["pitch"], oy + r * g["pitch"])
    for t in m.get("tags", []):
        tags[t["id"]] = (t["x"], t["y"])
    for t in m.get("removed_tags", []):
        tags.pop(t, None)
    return tags


def main(argv):
    if len(argv) < 4:
        sys.exit(__doc__)
    scenario = json.load(open(argv[1]))
    reader = scenario["device"]["reader"]
    if reader.get("shape", "circle") != "circle":
        sys.exit("rfid_trace_analysis: only circular detection regions")
    radius = reader["radius"]
    ant = reader.get("antenna", {})
    ax, ay = ant.get("x", 0.0), ant.get("y", 0.0)
    tags = tags_of(scenario)
    truth, reads = [], {}
    for line in open(argv[2]):
        d = json.loads(line)
        if "truth" in d:
            truth.append((d["t"], d["truth"]["x"], d["truth"]["y"]))
        elif "rfid" in d:
            reads[d["seq"]] = set(d["rfid"]["tag_ids"])
    if not truth:
        sys.exit("rfid_trace_analysis: the log has no truth lines")
    for spec in argv[3:]:
        name, _, path = spec.partition("=")
        poses = [json.loads(l) for l in open(path)]
        ts = [p["t"] for p in poses]
        errs, t0 = [], None
        for t, x, y in truth:
            i = bisect.bisect_right(ts, t) - 1
            if i < 0 or poses[i]["status"] == "initializing":
                continue
            t0 = t if t0 is None else t0
            errs.append((t - t0, math.hypot(poses[i]["x"] - x, poses[i]["y"] - y)))
        if not errs:
            print(f"{name}: never initialized")
            continue
        total = sum(e * e for _, e in errs)
        out = [f"{name}: RMSE {1e3 * math.sqrt(total / len(errs)):.1f} mm over {len(errs)} truth lines;"]
        for a, b in WINDOWS:
            w = [e for t, e in errs if a <= t < b]
            if w:
                rms = 1e3 * math.sqrt(sum(e * e for e in w) / len(w))
                share = 100 * sum(e * e for e in w) / total if total > 0 else 0
                out.append(f"[{a}, {b}) s {rms:.1f} mm ({share:.0f}% of the squared error)")
        cycles, inside, depth = 0, 0, 0.0
        for p in poses:
            if p["seq"] not in reads or p["status"] == "initializing":
                continue
            cycles += 1
            c, s = math.cos(p["theta"]), math.sin(p["theta"])
            px, py = p["x"] + c * ax - s * ay, p["y"] + s * ax + c * ay
            deepest = max((radius - math.hypot(px - tx, py - ty) for tid, (tx, ty) in tags.items()
                           if tid not in reads[p["seq"]]), default=-1.0)
            if deepest > 0:
                inside += 1
                depth += deepest
        if cycles:
            out.append(f"inside unread: {100 * inside / cycles:.1f}% of {cycles} read cycles"
                       + (f", {1e3 * depth / inside:.1f} mm deep on average" if inside else ""))
        print(" ".join(out))


if __name__ == "__main__":
    main(sys.argv)
