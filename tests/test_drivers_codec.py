"""Frame layout, DBC reader and codecs (drivers/dbc.py, drivers/layout.py).

The codecs are checked byte for byte against cantools on the project DBC, in
both directions, including the counter and CRC fields.
"""
from __future__ import annotations

import math
import random
import textwrap

import pytest
import yaml

from drivers import DriverConfigError, LayoutError
from drivers.dbc import load_dbc, parse_dbc
from drivers.e2e import E2EChecker, OK, OK_SYNC
from drivers.layout import DEFAULT_CONFIG_DIR, LayoutConfig
from runtime.frames import LOGICAL_FRAMES, load_frames

cantools = pytest.importorskip("cantools", reason="cantools (test extra) is needed for the cross-check")

DBC = DEFAULT_CONFIG_DIR / "arcnn-hil.dbc"
FRAMES = DEFAULT_CONFIG_DIR / "frames.yaml"
N_RANDOM = 400


@pytest.fixture(scope="module")
def layout():
    return load_frames()


@pytest.fixture(scope="module")
def db():
    return cantools.database.load_file(str(DBC), strict=True)


def crc8_bitwise(data: bytes) -> int:
    """Reference CRC-8 SAE J1850 (poly 0x1D, init 0xFF, xorout 0xFF), bit by bit."""
    crc = 0xFF
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc ^ 0xFF


def frames_mapping() -> dict:
    return yaml.safe_load(FRAMES.read_text())


def random_physical(codec, rng):
    """Random in-range physical values, quantised or not."""
    out = []
    for name in codec.signal_names:
        lo, hi = codec.limits(name)
        out.append(rng.uniform(lo, hi))
    return out


# --- layout ------------------------------------------------------------------------------


def test_default_layout_matches_the_program_contract(layout):
    assert [c.name for c in layout] == list(LOGICAL_FRAMES)
    for c in layout:
        assert c.signal_names == LOGICAL_FRAMES[c.name]
    ids = {c.name: c.can_id for c in layout}
    assert ids == {"sync": 0x080, "position": 0x181, "pressure": 0x182, "valve": 0x201,
                   "controller_status": 0x701, "emulator_status": 0x702}
    assert [c.dlc for c in layout] == [3, 8, 8, 4, 8, 8]
    for name in ("sync", "position", "pressure", "valve", "controller_status", "emulator_status"):
        c = layout[name]
        assert c.e2e is not None and c.counter_modulo == 15
        assert c.e2e.crc_index == 0 and c.e2e.counter_index == 1 and c.e2e.counter_shift == 0
    assert layout["position"].period_s == 1e-3 and layout["emulator_status"].period_s == 0.1
    assert layout.by_id(0x201) is layout["valve"] and layout.by_id(0x555) is None


def test_resolutions_and_ranges_meet_the_requirements(layout):
    pos = layout["position"]
    assert pos.resolution("position_m") <= 1e-6 and pos.limits("position_m")[1] >= 0.5
    assert pos.limits("position_m")[0] <= -0.5
    assert pos.resolution("velocity_m_s") <= 1e-5 and pos.limits("velocity_m_s")[1] >= 5.0
    prs = layout["pressure"]
    assert prs.resolution("p1_pa") <= 200 and prs.limits("p1_pa")[1] >= 13e6 and prs.limits("p2_pa")[0] == 0
    vlv = layout["valve"]
    assert vlv.resolution("valve_command_v") <= 1e-3 and vlv.limits("valve_command_v")[1] >= 10
    assert vlv.limits("valve_command_v")[0] <= -10
    assert layout["controller_status"].choices("state") == {
        0: "INIT", 1: "WAIT_SENSORS", 2: "READY", 3: "ARMED", 4: "FAULT", 5: "STOPPING"}
    assert layout["emulator_status"].choices("state") == {0: "RUNNING", 1: "VALVE_FAILSAFE", 2: "FAULT"}


def test_periods_agree_with_dbc_cycle_times(layout, db):
    for c in layout:
        assert db.get_message_by_name(c.message).cycle_time == round(c.period_s * 1000)


def test_can_id_override_and_config_checks(tmp_path):
    lay = load_frames(LayoutConfig(can_ids={"valve": 0x202, "sync": "0x81"}))
    assert lay["valve"].can_id == 0x202 and lay["sync"].can_id == 0x81
    # drivers/ knows no frame names: an unknown one is refused when the application's frames are laid out.
    with pytest.raises(LayoutError, match="can_ids.valv.*did you mean 'valve'"):
        load_frames(LayoutConfig(can_ids={"valv": 1}))
    with pytest.raises(DriverConfigError, match="11-bit"):
        LayoutConfig(can_ids={"valve": 0x800})
    with pytest.raises(LayoutError, match="share CAN ID"):
        load_frames(LayoutConfig(can_ids={"valve": 0x181}))


def test_layout_config_builds_with_the_schema():
    from runtime.config.schema import build

    cfg = build(LayoutConfig, {"frames_path": "frames.yaml", "can_ids": {"valve": 0x210}}, "layout")
    assert load_frames(cfg)["valve"].can_id == 0x210


def test_paths_resolve_against_base_dir_then_configs(tmp_path):
    m = frames_mapping()
    m["frames"]["valve"]["data_id"] = 0x4321
    m["dbc"] = str(DBC)
    (tmp_path / "rig.yaml").write_text(yaml.safe_dump(m))
    lay = load_frames(LayoutConfig(frames_path="rig.yaml"), base_dir=tmp_path)
    assert lay["valve"].data_id == 0x4321 and lay.frames_path == tmp_path / "rig.yaml"
    # a mapping file next to its own DBC
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "my.dbc").write_text(DBC.read_text())
    m["dbc"] = "my.dbc"
    (tmp_path / "sub" / "f.yaml").write_text(yaml.safe_dump(m))
    assert load_frames(tmp_path / "sub" / "f.yaml").dbc_path == tmp_path / "sub" / "my.dbc"
    # falling back to configs/ for the default name; dbc_path override
    assert load_frames(LayoutConfig(), base_dir=tmp_path).frames_path == FRAMES
    assert load_frames(LayoutConfig(dbc_path=str(tmp_path / "sub" / "my.dbc"))).dbc_path == tmp_path / "sub" / "my.dbc"
    # already-parsed mapping
    assert load_frames(mapping={**frames_mapping(), "dbc": str(DBC)})["position"].can_id == 0x181


@pytest.mark.parametrize("mutate, match", [
    (lambda m: m["frames"].pop("pressure"), r"missing logical frames \['pressure'\]"),
    (lambda m: m["frames"].update(presure=m["frames"]["pressure"]), "did you mean 'pressure'"),
    (lambda m: m["frames"]["valve"]["signals"].pop("enable"), r"missing logical signals \['enable'\]"),
    (lambda m: m["frames"]["valve"]["signals"].update(enabel="VLV_Enable"), "did you mean 'enable'"),
    (lambda m: m["frames"]["valve"].update(message="VALVE_CMD"), "did you mean 'VALVE_COMMAND'"),
    (lambda m: m["frames"]["valve"]["signals"].update(enable="VLV_Enabel"), "did you mean 'VLV_Enable'"),
    (lambda m: m["frames"]["valve"]["signals"].update(enable="VLV_Command"), "already used"),
    (lambda m: m["frames"]["valve"].update(perod_s=1), "did you mean 'period_s'"),
    (lambda m: m["frames"]["valve"].pop("counter"), "both counter and crc"),
    (lambda m: m["frames"]["valve"].pop("data_id"), "data_id: required"),
    (lambda m: m["frames"]["valve"].update(data_id=0x10000), "16-bit"),
    (lambda m: m["frames"]["valve"].update(crc="VLV_Counter", counter="VLV_CRC"), "unsigned 8-bit"),
    (lambda m: m["frames"]["valve"].update(counter="VLV_Command"), "already used|unsigned 2..8-bit"),
    (lambda m: m["frames"]["valve"].update(period_s=0), "must be > 0"),
    (lambda m: m.update(dbcc="x"), "did you mean 'dbc'"),
])
def test_bad_mappings_are_refused_with_the_key(mutate, match):
    m = frames_mapping()
    m["dbc"] = str(DBC)
    mutate(m)
    with pytest.raises(LayoutError, match=match):
        load_frames(mapping=m)


def test_missing_files_raise_layout_error(tmp_path):
    with pytest.raises(LayoutError, match="cannot read frame mapping"):
        load_frames(tmp_path / "nope.yaml")
    with pytest.raises(LayoutError, match="cannot read DBC"):
        load_frames(LayoutConfig(dbc_path=str(tmp_path / "nope.dbc")))


# --- codec round trips -------------------------------------------------------------------


def test_round_trip_within_half_a_step(layout):
    rng = random.Random(7)
    for c in layout:
        for _ in range(N_RANDOM):
            values = random_physical(c, rng)
            data = c.encode(values, rng.randrange(1000))
            assert isinstance(data, bytes) and len(data) == c.dlc
            back = c.decode(data)
            assert len(back) == len(values)
            for name, v, b in zip(c.signal_names, values, back):
                assert abs(b - v) <= c.resolution(name) / 2 * (1 + 1e-9), (c.name, name, v, b)
    assert all(c.saturations == 0 and c.nonfinite == 0 for c in layout)


def test_exact_values_survive(layout):
    pos = layout["position"]
    assert pos.decode(pos.encode((0.123456, -1.23456), 0)) == pytest.approx((0.123456, -1.23456), abs=1e-12)
    vlv = layout["valve"]
    assert vlv.decode(vlv.encode((-9.999, 1), 0)) == pytest.approx((-9.999, 1.0), abs=1e-12)
    cst = layout["controller_status"]
    assert cst.decode(cst.encode((3, 17, 65535, 250), 0)) == (3.0, 17.0, 65535.0, 250.0)


def test_saturation_at_range_ends(layout):
    vlv = load_frames()["valve"]  # fresh codec: its own counters
    lo, hi = vlv.limits("valve_command_v")
    assert (lo, hi) == (-32.768, 32.767)
    assert vlv.decode(vlv.encode((100.0, 1), 0))[0] == hi
    assert vlv.decode(vlv.encode((-100.0, 0), 0))[0] == lo
    assert vlv.decode(vlv.encode((hi, 1), 0))[0] == hi  # the end itself is not a saturation
    assert vlv.saturations == 2
    assert vlv.decode(vlv.encode((0.0, 5), 0))[1] == 1.0  # 1-bit flag
    assert vlv.decode(vlv.encode((0.0, -1), 0))[1] == 0.0
    prs = load_frames()["pressure"]
    assert prs.decode(prs.encode((-5e5, 1e9), 0)) == (0.0, float(2**24 - 1))
    cst = load_frames()["controller_status"]
    assert cst.decode(cst.encode((9, 300, 70000, -1), 0)) == (5.0, 255.0, 65535.0, 0.0)  # DBC [min|max] wins
    pos = load_frames()["position"]
    assert pos.decode(pos.encode((1e300, -1e300), 0)) == pytest.approx((8.388607, -83.88608))


def test_nonfinite_inputs_take_the_safe_path():
    vlv = load_frames()["valve"]
    assert vlv.decode(vlv.encode((math.nan, 1), 0)) == (0.0, 1.0)
    assert vlv.decode(vlv.encode((math.inf, 1), 0))[0] == 32.767
    assert vlv.decode(vlv.encode((-math.inf, math.nan), 0)) == (-32.768, 0.0)
    assert vlv.nonfinite == 3
    chk = E2EChecker(vlv.e2e)
    assert chk.check(vlv.encode((math.nan, 1), 4), 0) == OK_SYNC  # still a valid frame


def test_counter_is_written_modulo_15(layout):
    vlv = layout["valve"]
    assert [vlv.decode_counter(vlv.encode((0, 0), c)) for c in (0, 1, 14, 15, 16, 29, 30, 10**9)] == \
        [0, 1, 14, 0, 1, 14, 0, 10**9 % 15]
    chk = E2EChecker(vlv.e2e)
    assert [chk.check(vlv.encode((0.1, 1), c), c) for c in range(100)] == [OK_SYNC] + [OK] * 99


def test_wrong_number_of_values_is_a_programming_error(layout):
    with pytest.raises(ValueError):
        layout["position"].encode((1.0,), 0)


# --- byte-exact agreement with cantools -------------------------------------------------


def test_our_encode_decodes_identically_in_cantools(layout, db):
    rng = random.Random(11)
    for c in layout:
        msg = db.get_message_by_name(c.message)
        for i in range(N_RANDOM):
            values = random_physical(c, rng)
            counter = rng.randrange(10**6)
            data = c.encode(values, counter)
            ref = db.decode_message(msg.frame_id, data, decode_choices=False, scaling=True)
            ours = c.decode(data)
            for dbc_name, v in zip(c.dbc_signal_names, ours):
                assert ref[dbc_name] == pytest.approx(v, rel=1e-12, abs=1e-12), (c.name, dbc_name)
            if c.e2e is not None:
                names = [s.name for s in msg.signals]
                crc_name = next(n for n in names if n.endswith("_CRC"))
                cnt_name = next(n for n in names if n.endswith("_Counter"))
                assert ref[cnt_name] == counter % 15
                # CRC recomputed independently from cantools' view of the frame
                body = bytes(data[1:])
                assert ref[crc_name] == crc8_bitwise(bytes([c.data_id & 0xFF, c.data_id >> 8]) + body)
            # and cantools re-encoding its own decode gives the same bytes
            assert db.encode_message(msg.frame_id, ref, scaling=True, strict=True) == data


def test_cantools_encode_decodes_identically_in_ours(layout, db):
    rng = random.Random(12)
    for c in layout:
        msg = db.get_message_by_name(c.message)
        for _ in range(N_RANDOM):
            signals = {}
            for s in msg.signals:
                lo, hi = s.minimum, s.maximum
                raw = rng.randint(round((lo - s.offset) / s.scale), round((hi - s.offset) / s.scale))
                signals[s.name] = raw * s.scale + s.offset
            if c.e2e is not None:
                cnt = next(s.name for s in msg.signals if s.name.endswith("_Counter"))
                signals[cnt] = rng.randrange(15)
                # Our encoder with the same values produces the same frame, CRC included:
                ours = c.encode([signals[n] for n in c.dbc_signal_names], signals[cnt])
                crc = next(s.name for s in msg.signals if s.name.endswith("_CRC"))
                signals[crc] = ours[0]
            data = db.encode_message(msg.frame_id, signals, scaling=True, strict=True)
            assert c.decode(data) == pytest.approx([signals[n] for n in c.dbc_signal_names], rel=1e-12, abs=1e-12)
            if c.e2e is not None:
                assert data == ours
                assert c.decode_counter(data) == signals[cnt]
                assert E2EChecker(c.e2e).check(data, 0) == OK_SYNC


MIXED_DBC = textwrap.dedent('''\
    VERSION ""

    NS_ :
    \tCM_
    \tVAL_
    \tSIG_VALTYPE_

    BS_:

    BU_: A B

    BO_ 291 MIXED: 8 A
     SG_ M_CRC : 7|8@0+ (1,0) [0|255] "" B
     SG_ M_Counter : 11|4@0+ (1,0) [0|14] "" B
     SG_ M_Big : 23|12@0- (0.5,-3) [-1027|1020.5] "x" B
     SG_ M_Little : 36|10@1+ (0.25,10) [10|265.75] "y" B
     SG_ M_BigOdd : 35|6@0+ (2,0) [0|126] "" B
     SG_ M_Flag : 62|1@1+ (1,0) [0|1] "" B

    BO_ 292 SHORT: 3 A
     SG_ S_Val : 3|10@0- (0.01,0) [-5.12|5.11] "" B
     SG_ S_Lo : 16|8@1+ (1,0) [0|255] "" B

    CM_ SG_ 291 M_Big "A comment
    that spans lines and mentions
     SG_ X : 0|8@1+ (1,0) [0|0] unit B
    on purpose";
    BA_DEF_ BO_ "GenMsgCycleTime" INT 0 65535;
    BA_ "GenMsgCycleTime" BO_ 291 10;
    VAL_ 291 M_Flag 0 "off" 1 "on" ;
    ''')


def mixed_codecs(tmp_path):
    from drivers.layout import FrameCodec

    path = tmp_path / "mixed.dbc"
    path.write_text(MIXED_DBC)
    ours = load_dbc(path)
    mixed = FrameCodec("mixed", ours.messages["MIXED"], 291,
                       {"a": "M_Big", "b": "M_Little", "c": "M_BigOdd", "d": "M_Flag"},
                       ("a", "b", "c", "d"), 0.01, counter="M_Counter", crc="M_CRC", data_id=0xBEEF)
    short = FrameCodec("short", ours.messages["SHORT"], 292, {"v": "S_Val", "lo": "S_Lo"}, ("v", "lo"), 0.01)
    return path, ours, mixed, short


def test_dbc_reader_handles_multiline_comments_and_attributes(tmp_path):
    path, ours, _, _ = mixed_codecs(tmp_path)
    msg = ours.messages["MIXED"]
    assert list(msg.signals) == ["M_CRC", "M_Counter", "M_Big", "M_Little", "M_BigOdd", "M_Flag"]
    assert msg.cycle_time_ms == 10 and msg.dlc == 8 and msg.sender == "A"
    assert "spans lines" in msg.signals["M_Big"].comment
    assert msg.signals["M_Flag"].choices == {0: "off", 1: "on"}
    big = msg.signals["M_Big"]
    assert (big.start, big.length, big.little_endian, big.signed, big.scale, big.offset) == (23, 12, False, True, 0.5, -3.0)
    assert ours.nodes == ("A", "B")


def test_dbc_reader_agrees_with_cantools_on_the_project_dbc(db):
    ours = load_dbc(DBC)
    assert list(ours.messages) == [m.name for m in db.messages]
    for m in db.messages:
        o = ours.messages[m.name]
        assert (o.frame_id, o.dlc, o.sender, o.cycle_time_ms) == (m.frame_id, m.length, m.senders[0], m.cycle_time)
        for s in m.signals:
            x = o.signals[s.name]
            assert (x.start, x.length, x.little_endian, x.signed, x.scale, x.offset, x.minimum, x.maximum, x.unit) == (
                s.start, s.length, s.byte_order == "little_endian", s.is_signed, s.scale, s.offset,
                s.minimum, s.maximum, s.unit or "")
            assert x.choices == ({int(k): str(v) for k, v in s.choices.items()} if s.choices else {})


def test_motorola_and_mixed_byte_order_agree_with_cantools(tmp_path):
    path, _, mixed, short = mixed_codecs(tmp_path)
    ref = cantools.database.load_file(str(path), strict=True)
    assert mixed.e2e.crc_index == 0 and mixed.e2e.counter_index == 1 and mixed.e2e.counter_shift == 0
    rng = random.Random(5)
    for codec, frame_id in ((mixed, 291), (short, 292)):
        msg = ref.get_message_by_frame_id(frame_id)
        for _ in range(N_RANDOM):
            values = random_physical(codec, rng)
            counter = rng.randrange(15)
            data = codec.encode(values, counter)
            dec = ref.decode_message(frame_id, data, decode_choices=False)
            assert [dec[n] for n in codec.dbc_signal_names] == pytest.approx(codec.decode(data), abs=1e-9)
            for name, v, b in zip(codec.signal_names, values, codec.decode(data)):
                assert abs(b - v) <= codec.resolution(name) / 2 * (1 + 1e-9)
            if codec.e2e:
                assert dec["M_Counter"] == counter
                assert dec["M_CRC"] == crc8_bitwise(b"\xef\xbe" + data[1:])
            # reverse direction: cantools encodes, we decode
            again = ref.encode_message(frame_id, dec, strict=True)
            assert again == data
            assert codec.decode(again) == pytest.approx(codec.decode(data), abs=1e-12)


@pytest.mark.parametrize("sg, match", [
    ('SG_ X m1 : 8|8@1+ (1,0) [0|0] "" B', "multiplexed"),
    ('SG_ X : 60|8@1+ (1,0) [0|0] "" B', "exceed DLC"),
    ('SG_ X : 60|8@0+ (1,0) [0|0] "" B', "exceeds DLC"),
    ('SG_ X : 0|8@1+ (1,0) [0|0] "" B', "overlap"),
])
def test_unsupported_or_broken_signals_raise_layout_error(sg, match):
    from drivers.layout import FrameCodec

    text = f"""BO_ 100 M: 8 A
 SG_ Y : 0|8@1+ (1,0) [0|0] "" B
 {sg}
"""
    msg = parse_dbc(text).messages["M"]
    with pytest.raises(LayoutError, match=match):
        FrameCodec("m", msg, 100, {"y": "Y", "x": "X"}, ("y", "x"), 1.0)


def test_float_signals_and_extended_ids_are_refused(tmp_path):
    text = DBC.read_text().replace("BO_ 513 VALVE_COMMAND", f"BO_ {0x80000000 | 513} VALVE_COMMAND")
    p = tmp_path / "ext.dbc"
    p.write_text(text)
    with pytest.raises(LayoutError, match="extended"):
        load_frames(LayoutConfig(dbc_path=str(p)))
    text = DBC.read_text() + "SIG_VALTYPE_ 513 VLV_Command : 1;\n"
    p.write_text(text)
    with pytest.raises(LayoutError, match="float"):
        load_frames(LayoutConfig(dbc_path=str(p)))


def test_dbc_syntax_errors_name_the_line():
    with pytest.raises(LayoutError, match="line 2: malformed SG_"):
        parse_dbc('BO_ 1 M: 8 A\n SG_ X : 0|8@1 (1,0) [0|0] "" B\n')
    with pytest.raises(LayoutError, match="SG_ outside"):
        parse_dbc('SG_ X : 0|8@1+ (1,0) [0|0] "" B\n')
    with pytest.raises(LayoutError, match="unterminated"):
        parse_dbc('CM_ "abc\n')
