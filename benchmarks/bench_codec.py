#!/usr/bin/env python3
"""Codec and E2E cost per frame: our compiled codecs vs cantools.

    python3 benchmarks/bench_codec.py [--quick]

Prints a Markdown table: median microseconds per call (median over repeats
of the mean of a timed loop) for encode and decode of every frame of the
default layout, with cantools' ``encode_message`` / ``decode_message`` on the
same DBC for comparison, then the E2E check cost and a virtual-bus
send + recv round trip.  Needs cantools (the ``test`` extra) for its columns.
"""
from __future__ import annotations

import argparse
import datetime
import platform
import random
import statistics
import sys
import timeit
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from drivers.e2e import E2EChecker  # noqa: E402
from runtime.frames import load_frames  # noqa: E402


def per_call_us(fn, number: int, repeat: int) -> float:
    times = timeit.repeat(fn, number=number, repeat=repeat)
    return statistics.median(times) / number * 1e6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer iterations (smoke run)")
    args = ap.parse_args()
    number, repeat = (2_000, 3) if args.quick else (20_000, 7)

    layout = load_frames()
    try:
        import cantools

        db = cantools.database.load_file(str(layout.dbc_path))
    except ImportError:
        db = None

    rng = random.Random(3)
    print(f"{datetime.date.today().isoformat()}, {platform.python_implementation()} "
          f"{platform.python_version()}, {platform.machine()}, "
          f"{number} calls x {repeat} repeats, median\n")
    print("| frame | DLC | encode (ours) µs | decode (ours) µs | encode (cantools) µs | decode (cantools) µs |")
    print("|---|---:|---:|---:|---:|---:|")
    for c in layout:
        values = [rng.uniform(*c.limits(n)) for n in c.signal_names]
        data = c.encode(values, 5)
        enc = per_call_us(lambda: c.encode(values, 5), number, repeat)
        dec = per_call_us(lambda: c.decode(data), number, repeat)
        if db is not None:
            msg = db.get_message_by_name(c.message)
            signals = db.decode_message(msg.frame_id, data, decode_choices=False)
            ct_enc = per_call_us(lambda: db.encode_message(msg.frame_id, signals), number // 4, repeat)
            ct_dec = per_call_us(lambda: db.decode_message(msg.frame_id, data), number // 4, repeat)
            ct = f"{ct_enc:.2f} | {ct_dec:.2f}"
        else:
            ct = "n/a | n/a"
        print(f"| {c.name} | {c.dlc} | {enc:.2f} | {dec:.2f} | {ct} |")

    print("\n| E2E / link | µs per call |")
    print("|---|---:|")
    pos = layout["position"]
    frames = [pos.encode((0.1, 0.2), k) for k in range(15)]
    chk = E2EChecker.for_codec(pos)
    state = {"k": 0, "t": 0}

    def check_next():
        k = state["k"] = (state["k"] + 1) % 15
        state["t"] += 1_000_000
        chk.check(frames[k], state["t"])

    overhead = per_call_us(lambda: ((state["k"] + 1) % 15, state["t"] + 1), number, repeat)
    t_check = per_call_us(check_next, number, repeat)
    print(f"| E2EChecker.check, position frame, in sequence (OK) | {t_check - overhead:.2f} |")
    bad = bytearray(frames[0])
    bad[3] ^= 1
    bad = bytes(bad)
    print(f"| E2EChecker.check, CRC error | {per_call_us(lambda: chk.check(bad, 0), number, repeat):.2f} |")
    print(f"| E2EChecker.is_fresh | {per_call_us(lambda: chk.is_fresh(0, 5_000_000), number, repeat):.2f} |")
    print(f"| encode + check + decode (position) | "
          f"{per_call_us(lambda: pos.decode(pos.encode((0.1, 0.2), 3)), number, repeat) + t_check - overhead:.2f} |")

    from drivers.bus import BusConfig, open_link

    cfg = BusConfig(channel=f"bench-{random.getrandbits(32):08x}")
    with open_link(cfg) as tx, open_link(cfg, rx_ids=[pos.can_id]) as rx:
        payload = frames[1]

        def round_trip():
            tx.send(pos.can_id, payload)
            rx.recv(0.1)

        rt = per_call_us(round_trip, number // 4, repeat)
    print(f"| CanLink.send + recv over `virtual` (one receiver) | {rt:.2f} |")


if __name__ == "__main__":
    main()
