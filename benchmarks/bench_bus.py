#!/usr/bin/env python3
"""Bus cost per frame: python-can ``virtual`` against our ``arcnn_inproc``.

    python3 benchmarks/bench_bus.py [--quick] [--repeat N] [--number N]

Prints a Markdown table of median microseconds per operation (median over
repeats of the mean of a timed loop; ``time.perf_counter``), two buses on a
fresh channel, classic 8-byte frames:

* ``send + recv(0)``: ``bus.send(msg)`` then ``rx.recv(0)`` taking it (python-can API);
* ``send``, ``recv(0) of a queued frame``, ``empty recv(0)``: the parts alone;
* ``recv(1.0) of a queued frame``: a receive with a timeout that needs no wait;
* ``CanLink send + recv(0)``: the same through ``drivers.bus.CanLink`` (what the
  nodes call: Message construction, ID filter, bytes copy, receipt stamp);
* ``lockstep-like cycle``: through CanLink, 2 frames each way and an empty poll
  after each drain, i.e. 4 sends and 8 receives of which 4 find nothing (the
  per-cycle pattern profiled in issue 11).
"""
from __future__ import annotations

import argparse
import datetime
import platform
import statistics
import sys
import timeit
import uuid
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import can  # noqa: E402

from drivers.bus import BusConfig, open_link  # noqa: E402
from drivers.inproc import INPROC_INTERFACE  # noqa: E402

INTERFACES = ("virtual", INPROC_INTERFACE)


def per_call_us(fn, number: int, repeat: int) -> float:
    times = timeit.repeat(fn, number=number, repeat=repeat)
    return statistics.median(times) / number * 1e6


def channel() -> str:
    return f"bench-bus-{uuid.uuid4().hex[:8]}"


def bench_raw(interface: str, number: int, repeat: int) -> dict[str, float]:
    ch = channel()
    tx = can.Bus(interface=interface, channel=ch, ignore_config=True)
    rx = can.Bus(interface=interface, channel=ch, ignore_config=True)
    try:
        msg = can.Message(arbitration_id=0x181, data=bytes(range(8)), is_extended_id=False)
        send, recv = tx.send, rx.recv
        out: dict[str, float] = {}

        def send_recv():
            send(msg)
            recv(0)

        out["send + recv(0)"] = per_call_us(send_recv, number, repeat)
        out["send"] = per_call_us(lambda: send(msg), number, repeat)  # fills rx's queue ...
        out["recv(0) of a queued frame"] = per_call_us(lambda: recv(0), number, repeat)  # ... this empties it
        for _ in range(number * repeat):
            send(msg)
        out["recv(1.0) of a queued frame"] = per_call_us(lambda: recv(1.0), number, repeat)
        assert recv(0) is None, "the timed loops must have emptied the queue"
        out["empty recv(0)"] = per_call_us(lambda: recv(0), number, repeat)
        return out
    finally:
        tx.shutdown()
        rx.shutdown()


def bench_link(interface: str, number: int, repeat: int) -> dict[str, float]:
    cfg = BusConfig(interface=interface, channel=channel())
    with open_link(cfg, rx_ids=[0x080, 0x181, 0x281]) as emulator, open_link(cfg, rx_ids=[0x201]) as controller:
        payload = bytes(range(8))
        out: dict[str, float] = {}

        def send_recv():
            emulator.send(0x181, payload)
            controller.recv(0.0)

        out["CanLink send + recv(0)"] = per_call_us(send_recv, number, repeat)

        def cycle():
            emulator.send(0x181, payload)
            emulator.send(0x281, payload)
            controller.recv(0.0)
            controller.recv(0.0)
            controller.recv(0.0)  # empty: the drain's last look
            controller.recv(0.0)  # empty: the waiter's poll
            controller.send(0x201, payload)
            controller.send(0x201, payload)
            emulator.recv(0.0)
            emulator.recv(0.0)
            emulator.recv(0.0)
            emulator.recv(0.0)

        out["lockstep-like cycle (4 send, 8 recv)"] = per_call_us(cycle, max(number // 4, 1), repeat)
        assert emulator.tx_errors == controller.tx_errors == 0
        return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer iterations (smoke run)")
    ap.add_argument("--number", type=int, help="calls per timed loop")
    ap.add_argument("--repeat", type=int, help="timed loops (the median is reported)")
    args = ap.parse_args()
    number, repeat = (2_000, 3) if args.quick else (20_000, 7)
    number = args.number or number
    repeat = args.repeat or repeat

    rows: dict[str, dict[str, float]] = {}
    for interface in INTERFACES:
        for name, us in {**bench_raw(interface, number, repeat), **bench_link(interface, number, repeat)}.items():
            rows.setdefault(name, {})[interface] = us

    print(f"{datetime.date.today().isoformat()}, {platform.python_implementation()} "
          f"{platform.python_version()}, python-can {can.__version__}, {platform.machine()}, "
          f"{number} calls x {repeat} repeats, median µs per operation\n")
    print(f"| operation | virtual µs | {INPROC_INTERFACE} µs | virtual / {INPROC_INTERFACE} |")
    print("|---|---:|---:|---:|")
    for name, r in rows.items():
        v, i = r["virtual"], r[INPROC_INTERFACE]
        print(f"| {name} | {v:.2f} | {i:.2f} | {v / i:.1f}x |")


if __name__ == "__main__":
    main()
