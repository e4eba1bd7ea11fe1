"""Write a long ULog for the arc-identify speed figure: a recorded log repeated end to end, its
rate-loop topics (vehicle_torque_setpoint, vehicle_thrust_setpoint, vehicle_angular_velocity)
resampled to RATE_HZ.

    python tools/long_ulog.py IN.ulg OUT.ulg [--minutes 10] [--rate-hz 250]
"""

from __future__ import annotations

import argparse

import numpy as np
from pyulog import ULog

FAST = ("vehicle_torque_setpoint", "vehicle_thrust_setpoint", "vehicle_angular_velocity")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("src")
    ap.add_argument("dst")
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--rate-hz", type=float, default=250.0)
    args = ap.parse_args(argv)
    ulog = ULog(args.src)
    span = int(ulog.last_timestamp - ulog.start_timestamp) + 1
    repeats = int(np.ceil(args.minutes * 60e6 / span))
    for d in ulog.data_list:
        ts = d.data["timestamp"].astype(np.int64)
        if d.name in FAST and len(ts) > 1:
            new_t = np.arange(ts[0], ts[-1], int(1e6 / args.rate_hz), dtype=np.int64)
            data = {}
            for k, v in d.data.items():
                if k in ("timestamp", "timestamp_sample"):
                    data[k] = (new_t if k == "timestamp" else new_t).astype(v.dtype)
                elif np.issubdtype(v.dtype, np.floating):
                    data[k] = np.interp(new_t, ts, v).astype(v.dtype)
                else:
                    data[k] = v[np.clip(np.searchsorted(ts, new_t), 0, len(v) - 1)]
            d.data = data
            ts = new_t
        out = {}
        for k, v in d.data.items():
            if k in ("timestamp", "timestamp_sample"):
                out[k] = np.concatenate([v.astype(np.int64) + r * span for r in range(repeats)]).astype(v.dtype)
            else:
                out[k] = np.tile(v, repeats)
        d.data = out
    ulog.write_ulog(args.dst)
    print(f"{args.dst}: {repeats} x {span / 1e6:.1f} s, rate loop at {args.rate_hz:g} Hz")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
