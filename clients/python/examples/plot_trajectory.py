#!/usr/bin/python3
"""Plots a device's recorded trajectory with its 95 % position covariance ellipses.

    # a running locd, e.g. the demo fleet:
    build/server/locd --demo --demo-key demo-key-0123456789 --listen 127.0.0.1:50051 &
    sleep 110  # let the fleet drive (history: one entry per 0.1 s, 1000 entries)
    PYTHONPATH=build/clients/python /usr/bin/python3 clients/python/examples/plot_trajectory.py \
        --server 127.0.0.1:50051 --key demo-key-0123456789 --scale 10 --ellipse-every 15 \
        --device tenants/demo/sites/warehouse/devices/agv-1 --out docs/python_trajectory.png

The ellipse of a pose is the 95 % region of its (x, y) marginal: the eigenvectors of the 2x2
covariance block, half-axes sqrt(5.991 * eigenvalue) (chi-square, 2 degrees of freedom).
"""

import argparse
import math
import os
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.patches import Ellipse  # noqa: E402

import locd  # noqa: E402

CHI2_2DOF_95 = 5.991


def ellipse_params(cov):
    """(width, height, angle_deg) of the 95 % ellipse of the (x, y) block of a 3x3 covariance."""
    a, b, c = cov[0][0], cov[0][1], cov[1][1]
    tr, det = a + c, a * c - b * b
    disc = math.sqrt(max(tr * tr / 4 - det, 0.0))
    l1, l2 = tr / 2 + disc, max(tr / 2 - disc, 0.0)
    angle = math.degrees(math.atan2(l1 - a, b)) if abs(b) > 1e-15 else (0.0 if a >= c else 90.0)
    return 2 * math.sqrt(CHI2_2DOF_95 * l1), 2 * math.sqrt(CHI2_2DOF_95 * l2), angle


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--server", default="127.0.0.1:50051")
    ap.add_argument("--key", default=os.environ.get("LOCD_KEY", ""))
    ap.add_argument("--tls", action="store_true")
    ap.add_argument("--ca-file")
    ap.add_argument("--device", default="tenants/demo/sites/warehouse/devices/agv-1")
    ap.add_argument("--seconds", type=float, default=0,
                    help="only the last SECONDS of history (0 = all retained)")
    ap.add_argument("--ellipse-every", type=int, default=10, help="an ellipse every N poses")
    ap.add_argument("--scale", type=float, default=1.0, help="magnify the ellipses N times")
    ap.add_argument("--out", default="trajectory.png")
    args = ap.parse_args()

    c = locd.Client(args.server, key=args.key, tls=args.tls, ca_file=args.ca_file)
    try:
        start = None
        if args.seconds > 0:
            start = c.get_pose(args.device).t - args.seconds
        traj = c.history(args.device, start=start)
    except locd.Error as e:
        print(f"plot_trajectory: {e}", file=sys.stderr)
        return 1
    poses = [p for p in traj if p.status == "TRACKING"]
    if not poses:
        print(f"plot_trajectory: no tracking poses in the history of {args.device}", file=sys.stderr)
        return 1

    fig, ax = plt.subplots(figsize=(8, 6), dpi=110)
    ax.plot([p.x for p in poses], [p.y for p in poses], "-", color="tab:blue", lw=1.2,
            label=f"estimate ({len(poses)} poses)")
    for p in poses[:: max(1, args.ellipse_every)]:
        w, h, ang = ellipse_params(p.covariance)
        ax.add_patch(Ellipse((p.x, p.y), w * args.scale, h * args.scale, angle=ang, fill=False,
                             color="tab:red", lw=0.8, alpha=0.8))
    ax.plot([], [], color="tab:red", lw=0.8,
            label="95 % covariance ellipse" + (f" (x{args.scale:g})" if args.scale != 1 else ""))
    ax.plot(poses[0].x, poses[0].y, "go", label="first")
    ax.plot(poses[-1].x, poses[-1].y, "ks", label="last")
    span = (poses[-1].t - poses[0].t)
    ax.set_title(f"{args.device.rsplit('/', 1)[-1]}: {span:.0f} s of history "
                 f"({poses[-1].filter or 'filter'})")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize="small")
    fig.tight_layout()
    fig.savefig(args.out)
    print(f"plot_trajectory: {len(poses)} poses of {args.device} -> {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
