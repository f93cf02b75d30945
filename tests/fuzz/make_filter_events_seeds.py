#!/usr/bin/env python3
"""Writes the seed inputs of the filter_events fuzz target (tests/fuzz/filter_events_fuzzer.cc)
into tests/fuzz/corpus/filter_events/: a vehicle driving along a tag row of the target's 8 x 8
grid (0.25 m pitch, 0.1 m detection circle) at 0.1 m/s, odometry every 10 ms and a read cycle
every 20 ms, for some of the filter kinds, with and without missed reads and a pose fix.
The encoding is the target's Decode(). Plain Python 3:  python3 tests/fuzz/make_filter_events_seeds.py
"""
import math
import os
import random

# kKinds of filter_events_fuzzer.cc, in its order (the first byte of an input indexes it).
KINDS = ["odometry", "qekf", "cekf", "cekf_ht", "cekf_pass", "cekf_mh", "pf:30"]
OUT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "corpus", "filter_events")


def u16(v, lo, hi):
    q = round((v - lo) / (hi - lo) * 65535)
    q = max(0, min(65535, q))
    return bytes([q & 0xFF, q >> 8])


def drive(kind, miss=0.0, fix_at=None, seconds=6.0, seed=1):
    rng = random.Random(seed)
    out = bytearray([KINDS.index(kind)])
    x, y, th = 0.05, 0.53, 0.0
    t_ms = 0
    step = 0
    while t_ms < seconds * 1000:
        # odometry, 10 ms, 1 mm forward
        out += bytes([0, 10]) + u16(0.001, -0.05, 0.05) + u16(0.0, -0.01, 0.01) + u16(0.0, -0.3, 0.3)
        t_ms += 10
        x += 0.001
        step += 1
        if step % 2 == 0:
            tags = []
            for c in range(8):
                if math.hypot(x - 0.25 * c, y - 0.5) <= 0.1 and rng.random() >= miss:
                    tags.append(2 * 8 + c)
            out += bytes([1, 0, len(tags)]) + bytes(tags)
        if fix_at is not None and abs(t_ms - fix_at * 1000) < 5:
            # pose fix with heading, variances 1e-4 (x, y) and 1e-3 (theta): 10 ** v on [-8, 1]
            out += bytes([2, 1]) + u16(x, -0.5, 2.5) + u16(y, -0.5, 2.5) + bytes([1]) + u16(th, -4, 4)
            out += u16(-4, -8, 1) + u16(-4, -8, 1) + u16(-3, -8, 1)
    return bytes(out)


def main():
    os.makedirs(OUT, exist_ok=True)
    seeds = {
        "drive_cekf_mh.bin": drive("cekf_mh"),
        "drive_cekf_pass_miss20.bin": drive("cekf_pass", miss=0.2, seed=2),
        "drive_cekf_mh_miss20_fix.bin": drive("cekf_mh", miss=0.2, fix_at=3.0, seed=3),
        "drive_pf.bin": drive("pf:30", seconds=3.0),
        "drive_qekf_fix.bin": drive("qekf", fix_at=2.0, seconds=4.0),
        "drive_cekf_ht.bin": drive("cekf_ht", seconds=4.0),
    }
    for name, data in seeds.items():
        with open(os.path.join(OUT, name), "wb") as f:
            f.write(data)
        print(f"{name}: {len(data)} bytes")


if __name__ == "__main__":
    main()
