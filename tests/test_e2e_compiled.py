"""The compiled common case of E2EChecker.check (drivers/e2e.py _compiled_class) against the generic method.

Every checker runs the compiled ``check``; it must return what the generic
method returns and leave every slot as the generic method would, on any mix
of good, corrupt, short, repeated, jumped, bunched and late frames and resets.
"""
from __future__ import annotations

import random

import pytest

from drivers.e2e import OK, E2EChecker, E2EConfig
from runtime.frames import load_frames

MS = 1_000_000


def pair(codec, period_s):
    """A compiled checker and one of the same set-up running the generic method only."""
    make = (lambda: E2EChecker.for_codec(codec, E2EConfig(), period_s)) if period_s is not None \
        else (lambda: E2EChecker(codec.e2e))
    fast, slow = make(), make()
    slow.__class__ = E2EChecker  # same slots, the class's own check
    assert type(fast) is not E2EChecker and isinstance(fast, E2EChecker)
    return fast, slow


@pytest.mark.parametrize("name", ["sync", "position", "pressure", "valve"])
@pytest.mark.parametrize("period_s", [1e-3, None])
def test_compiled_check_matches_the_generic_one(name, period_s):
    codec = load_frames()[name]
    rng = random.Random(hash((name, period_s)) & 0xFFFF)
    slots = [s for s in E2EChecker.__slots__ if s != "_crc"]
    fast_path = 0
    for _ in range(10):
        fast, slow = pair(codec, period_s)
        t = counter = 0
        for _ in range(300):
            counter += 1 if rng.random() < 0.7 else rng.randrange(0, 8)
            data = codec.encode(tuple(rng.uniform(-0.01, 0.01) for _ in codec.signal_names), counter)
            r = rng.random()
            if r < 0.05:
                data = bytes([data[0] ^ 0x01]) + data[1:]  # CRC error
            elif r < 0.07:
                data = data[:-1]  # wrong length
            t += rng.choice([MS, MS, 990_000, 100_000, 7 * MS, 0, 1_500_000])
            if rng.random() < 0.01:
                fast.reset()
                slow.reset()
            got, want = fast.check(data, t), slow.check(data, t)
            assert got == want
            fast_path += got == OK
            assert [getattr(fast, s) for s in slots] == [getattr(slow, s) for s in slots]
    assert fast_path > 500  # the mix holds plenty of the common case (in-sequence OK frames)


def test_compiled_port_offers_match_the_class_methods():
    """SensorInput/CommandInput offer (decode inlined, compiled at construction) against the
    class's own offer: same status and the same port and checker state after every frame."""
    from runtime.frames import CommandInput, SensorInput

    layout = load_frames()
    rng = random.Random(7)
    codecs = [layout["position"], layout["pressure"], layout["valve"], layout["sync"]]
    for make, attrs in ((lambda: SensorInput(layout, E2EConfig(), 1e-3),
                         ("position_m", "velocity_m_s", "p1_pa", "p2_pa", "position_rx_ns", "pressure_rx_ns",
                          "position_seq", "pressure_seq", "rejected", "last_reject_status")),
                        (lambda: CommandInput(layout, E2EConfig(), 1e-3),
                         ("command_v", "enabled", "rx_ns", "seq", "rejected"))):
        fast, slow = make(), make()
        assert fast.offer.__name__ == "offer" and "offer" in vars(fast)  # the compiled one is installed
        counters = [0] * len(codecs)
        t = 0
        for _ in range(2000):
            i = rng.randrange(len(codecs))
            counters[i] += 1 if rng.random() < 0.8 else rng.randrange(0, 5)
            codec = codecs[i]
            data = codec.encode(tuple(rng.uniform(-2.0, 2.0) for _ in codec.signal_names), counters[i])
            if rng.random() < 0.05:
                data = bytes([data[0] ^ 0x10]) + data[1:]
            t += rng.choice([500_000, MS, 3 * MS])
            assert fast.offer(codec.can_id, data, t) == type(slow).offer(slow, codec.can_id, data, t)
            assert [getattr(fast, a) for a in attrs] == [getattr(slow, a) for a in attrs]
        assert fast.rejected > 0 and fast.rejected < 1000  # both accepted and rejected frames were seen
