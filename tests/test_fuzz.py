"""A short frame fuzz through both nodes in lockstep (benchmarks/fuzz_frames.py runs 10⁶ frames).

3·10⁴ hostile frames, 3000 of each kind (foreign IDs, remote, extended-ID
and FD frames, error frames, garbage and wrong DLCs on our IDs, replays,
forged SYNC, a second sender), injected as python-can messages by a third
node on the rig's virtual channel between quiet stretches in which the rig
is reset and re-arms.  No exception, no unsafe command, every fault latched
with a code its kind can cause, and traffic the links must ignore latches
nothing.  The checker itself is tested to see an unsafe command and an
exception.
"""
from __future__ import annotations

import os
import sys

import pytest

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "benchmarks"))

import fuzz_frames as ff  # noqa: E402
from runtime.control.supervisor import Fault  # noqa: E402

SHORT = 30_000
RATE = 12  # frames per fuzzed cycle: 250 fuzzed cycles x 12 = 3000 frames per kind


@pytest.fixture(scope="module")
def short_fuzz():
    return ff.fuzz(SHORT, seed=1, rate=RATE)


def test_no_exception_and_no_unsafe_command(short_fuzz):
    r = short_fuzz
    assert r.frames == SHORT and r.cycles == len(ff.KINDS) * ff.EPISODE
    assert r.exceptions == 0, r.first_exception
    assert r.unsafe == 0, r.unsafe_examples
    assert r.valve_frames_checked == r.cycles  # one valve frame a cycle, every one checked


def test_every_kind_was_sent_and_reached_the_nodes(short_fuzz):
    r = short_fuzz
    assert r.frames_by_kind == {k: SHORT // len(ff.KINDS) for k in ff.KINDS}
    assert r.controller_frames_rejected > 0 and r.emulator_sync_rejected > 0  # the checkers saw the forgeries


def test_faults_have_the_codes_of_their_kind(short_fuzz):
    r = short_fuzz
    assert not r.unexpected_faults, r.unexpected_faults
    for kind in ("foreign", "remote", "extended", "fd"):
        assert kind not in r.faults_by_kind, (kind, r.faults_by_kind)  # the links drop these
    assert set(r.faults_by_kind["error"]) & {Fault.BUS_OFF, Fault.BUS_ERROR}
    assert set(r.faults_by_kind["second"]) & {Fault.FOREIGN_SENDER, Fault.E2E_ERROR_STREAK}
    assert r.emulator_sync_faults > 0  # forged SYNC jumps: emulator faults, not emulated time


def test_the_rig_recovers_after_every_kind(short_fuzz):
    """Each episode's quiet part ends armed: reset, inputs valid, axis at rest, armed again."""
    assert short_fuzz.episodes_rearmed == short_fuzz.episodes == len(ff.KINDS)


def test_the_checker_sees_an_unsafe_command():
    f = ff.Fuzzer(seed=2)
    try:
        f.rig.node.safe_command_v = 3.0  # a "safe" command that moves the axis
        r = f.run(2000, rate=5, kinds=("foreign",))
    finally:
        f.close()
    assert r.unsafe > 0 and "enable 0" in r.unsafe_examples[0]


def test_the_checker_counts_exceptions():
    f = ff.Fuzzer(seed=3)
    original = f.rig.emulator.on_frame

    def fragile(can_id, data, t):
        if len(data) == 0:
            raise IndexError("empty payload")
        return original(can_id, data, t)

    f.rig.emulator.on_frame = fragile
    try:
        r = f.run(2000, rate=8, kinds=("garbage",))
    finally:
        f.close()
    assert r.exceptions > 0 and "IndexError" in r.first_exception


def test_the_emulator_does_not_follow_a_second_valve_sender():
    """The emulator counts the genuine controller's frames it rejects as repeats (an impostor ran
    the counter ahead) and centres its valve; it never follows the impostor while the controller is safe."""
    r = ff.fuzz(6000, seed=4, rate=12, kinds=("second",))
    assert r.emulator_forged_commands_followed_while_controller_safe == 0
