"""Run records of simulated runs, and reading any record (sim or real time) back.

Writing: ``sim --out DIR`` gives every run its own record, ``DIR/<controller>_case<N>/``
(config.yaml with the layout files, can.blf of the controller node's link in
lockstep, signals.npy.xz, summary.json with the run's ``sim --json`` metrics),
plus ``DIR/summary.json``, the list ``sim --json`` prints (:func:`write_listing`:
every run whose record is in DIR, also those of earlier invocations, each
saying which invocation wrote it).  The writers'
rings are sized for the whole run, so a simulated record never drops a row
or a frame however far the writer threads fall behind.

Reading: :func:`load_record` gives a :class:`Record` (columns as float64
arrays, derived columns, the configuration, the summary, the CAN frames);
:func:`find_records` lists the records in a directory.
"""
from __future__ import annotations

import json
import math
import re
import shutil
from pathlib import Path

import numpy as np

from runtime.node.recorder import DERIVED, SAME_AS, significant_bits
from runtime.record.dirs import CAN_FORMATS, CAN_STEM, CONFIG_NAME, SIGNALS_NAME, SUMMARY_NAME, read_summary

CAN_NAMES = tuple(f"{CAN_STEM}.{fmt}" for fmt in CAN_FORMATS)  # can.blf, can.asc, can.log, can.csv
#: ``DIR/summary.json`` of `sim --out DIR`: the list of its runs (:func:`write_listing`).
LISTING_NAME = "summary.json"


def _pow2_at_least(n: int) -> int:
    p = 64
    while p < n:
        p <<= 1
    return p


def sim_record_name(controller: str, case: int) -> str:
    return f"{controller}_case{case}"


class SimRecording:
    """The record of one simulated run under ``cfg.record.dir`` (see the module doc).

    ``link``: the controller node's link in lockstep (its frames make the CAN
    log), None for the direct transport (no bus, no CAN log).
    """

    def __init__(self, cfg, controller: str, case: int, transport: str, columns, dtypes, n_rows: int,
                 link=None, frames_per_row: int = 5):
        from runtime.config.snapshot import copy_layout_files, program_version, record_config
        from runtime.record.dirs import RecordDir
        from runtime.record.signals import SignalWriter

        out = Path(cfg.record.dir)
        name = sim_record_name(controller, case)
        old = out / name
        if is_record(old):
            shutil.rmtree(old)  # `sim --out` again: the run's record is replaced, as its CSV was
        self.rec = RecordDir.create(out, name, config=record_config(cfg), version=program_version(),
                                    can_format=cfg.record.can_format, stamp=False)
        copy_layout_files(cfg, self.rec.path)
        self.signals = SignalWriter(self.rec.signal_log_path, columns, dtypes, capacity_rows=_pow2_at_least(n_rows + 1))
        self.can = None
        if link is not None:
            from drivers.canlog import CanRecorder

            self.can = CanRecorder.for_link(link, self.rec.can_log_path,
                                            capacity=_pow2_at_least(n_rows * frames_per_row + 64))
        self.extra = {"role": "sim", "transport": transport, "columns": list(columns),
                      "significant_bits": significant_bits(columns)}
        if self.can is not None:
            self.extra["can_epoch_offset_ns"] = self.can.epoch_offset_ns
        self.rec.summary.write(record=self.extra)
        self.put = self.signals.put

    def close(self, metrics: dict) -> Path:
        files = {"signals": self.signals.close()}
        if self.can is not None:
            files["can"] = self.can.close()
        self.rec.close(**metrics, record_files=files)
        return self.rec.path


# --------------------------------------------------------------------------------------
# Reading


def is_record(path: str | Path) -> bool:
    p = Path(path)
    return p.is_dir() and (p / SIGNALS_NAME).is_file() and ((p / SUMMARY_NAME).is_file()
                                                            or (p / CONFIG_NAME).is_file())


def why_not_record(path: str | Path) -> str:
    """What keeps ``path`` from being a record, one phrase naming the file (for the error line)."""
    p = Path(path)
    if not p.exists():
        return f"{p}: no such file or directory"
    if not p.is_dir():
        return f"{p}: not a directory (a run record is a folder: give the folder)"
    sig = p / SIGNALS_NAME
    if (p / SUMMARY_NAME).exists() or (p / CONFIG_NAME).exists():
        return f"{sig}: " + ("missing" if not sig.exists() else "not a regular file") + " (the signal log)"
    return f"{p}: no run record here (a record holds {SIGNALS_NAME} and summary.json)"


def find_records(path: str | Path) -> list[Path]:
    """``path`` itself when it is a record, else the records directly inside it (sorted)."""
    p = Path(path)
    if is_record(p):
        return [p]
    if not p.is_dir():
        return []
    return sorted(c for c in p.iterdir() if is_record(c))


class RecordError(ValueError):
    """The record cannot be read (the message names the file and what is wrong with it)."""


class Record:
    """One record read back: signals, summary, configuration, CAN log."""

    def __init__(self, path: str | Path):
        from runtime.record.reader import read_records

        self.path = Path(path)
        #: What is wrong with the record, one line each naming the file (shown by report and replay).
        self.problems: list[str] = []
        self.summary = self._read_summary()
        signals = self.path / SIGNALS_NAME
        if not signals.is_file():  # a FIFO would block the reader, a directory raise
            raise RecordError(f"{signals}: " + ("missing" if not signals.exists() else "not a regular file"))
        try:
            log = read_records(signals)
        except (OSError, ValueError) as exc:
            raise RecordError(str(exc) if str(signals) in str(exc) else f"{signals}: {exc}") from exc
        named = self.summary.get("record", {}).get("columns") if isinstance(self.summary.get("record"), dict) else None
        if isinstance(named, list) and list(log.records.dtype.names or ()) != named:
            diff = sorted(set(log.records.dtype.names or ()) ^ set(map(str, named)))[:4]
            raise RecordError(f"{signals}: its header's columns are not the ones summary.json record.columns names "
                              f"({diff or 'order'}): a damaged header or summary; the rows cannot be trusted")
        row_bytes = self.summary.get("record_files", {}).get("signals", {}).get("row_bytes") \
            if isinstance(self.summary.get("record_files"), dict) and \
            isinstance(self.summary["record_files"].get("signals"), dict) else None
        if isinstance(row_bytes, int) and row_bytes != log.records.dtype.itemsize:
            raise RecordError(f"{signals}: its header's rows are {log.records.dtype.itemsize} bytes, the writer's "
                              f"{row_bytes} (summary.json): a damaged header; the rows cannot be trusted")
        self.data = log.records
        self.header_rows = log.header_rows
        self.torn_bytes = log.torn_bytes
        self.columns = tuple(self.data.dtype.names or ())
        if log.torn_bytes:
            self.problems.append(f"{signals}: {log.torn_bytes} byte(s) after row {len(self.data)} are torn or "
                                 "corrupt (killed writer, cut copy, damage): read the first "
                                 f"{len(self.data)} row(s) only")
        elif len(self.data) < log.header_rows:
            self.problems.append(f"{signals}: its header counts {log.header_rows} rows but only {len(self.data)} "
                                 "are there")
        rows = self.summary.get("record_files", {}).get("signals", {}).get("rows_written")
        if isinstance(rows, int) and rows > len(self.data):
            self.problems.append(f"{signals}: {len(self.data)} of the {rows} rows the run wrote are readable; "
                                 "the summary's figures are of the whole run")
        self._cache: dict[str, np.ndarray] = {}
        self._config = None
        self._config_error = None
        self._check_types()
        recovered = self.meta.get("recovered") if isinstance(self.meta, dict) else None
        if isinstance(recovered, dict):
            owner = recovered.get("owner") if isinstance(recovered.get("owner"), dict) else {}
            self.problems.append(f"{self.path}: recovered from {recovered.get('from')!r}, the staging folder of a "
                                 f"daemon (pid {owner.get('pid')}) killed before it named this segment: why the "
                                 "segment was cut (arming or interval) is not known")
        if self.summary and "closed_unix" not in self.meta:
            self.problems.append(f"{self.path / 'summary.json'}: the record was not closed (the process was killed, "
                                 "or is still running): no end-of-run figures; the rows and frames are read as far "
                                 "as they were flushed")

    def _read_summary(self) -> dict:
        """``summary.json`` as a dict; a missing or damaged one is a problem, read as empty."""
        p = self.path / "summary.json"
        if not p.exists():
            self.problems.append(f"{p}: missing (killed before it was written, or removed)")
            return {}
        if not p.is_file():
            self.problems.append(f"{p}: not a regular file")
            return {}
        try:
            data = json.loads(p.read_bytes().decode("utf-8"))
        except (OSError, UnicodeDecodeError) as exc:
            self.problems.append(f"{p}: unreadable: {exc}")
            return {}
        except ValueError as exc:
            self.problems.append(f"{p}: not valid JSON: {exc}")
            return {}
        if not isinstance(data, dict):
            self.problems.append(f"{p}: a JSON {type(data).__name__}, expected an object")
            return {}
        return data

    # Keys read from the summary and the types they must have (a hand-edited summary.json).
    _SUMMARY_TYPES = {"record": dict, "record_files": dict, "recording": dict, "loop": dict, "controller": str,
                      "transport": str}
    _META_TYPES = {"role": str, "transport": str, "controller": str, "reason": str, "previous": str,
                   "can_log": str, "can_epoch_offset_ns": int}

    def _check_types(self) -> None:
        p = self.path / "summary.json"
        s = self.summary

        def bad(where, key, value, want):
            self.problems.append(f"{p}: {where}{key} is {type(value).__name__} {value!r:.40}, expected "
                                 f"{want}: ignored")

        for key, want in self._SUMMARY_TYPES.items():
            if key in s and s[key] is not None and not isinstance(s[key], want):
                bad("", key, s[key], want.__name__)
                s.pop(key)
        meta = s.get("record", {})
        for key, want in self._META_TYPES.items():
            v = meta.get(key)
            if v is not None and (not isinstance(v, want) or isinstance(v, bool)):
                bad("record.", key, v, want.__name__)
                meta.pop(key)
        for where in (s, meta):
            case = where.get("case")
            if case is not None and (isinstance(case, bool) or not isinstance(case, int)):
                bad("record." if where is meta else "", "case", case, "int")
                where.pop("case")
        for sub, val in list(s.get("record_files", {}).items()):
            if not isinstance(val, dict):
                bad("record_files.", sub, val, "dict")
                s["record_files"].pop(sub)
        for where, d in (("recording.", s.get("recording", {})),
                         ("record_files.signals.", s.get("record_files", {}).get("signals", {})),
                         ("record_files.can.", s.get("record_files", {}).get("can", {}))):
            for sub, val in list(d.items()):
                if (sub.endswith("_dropped") or sub.startswith(("rows_", "frames_"))) and val is not None \
                        and (isinstance(val, bool) or not isinstance(val, int)):
                    bad(where, sub, val, "int")
                    d.pop(sub)
        # Summaries name their layout "<what>/<version>"; this program reads version 1.
        for where, d in (("", s), ("loop.", s.get("loop", {}))):
            m = re.fullmatch(r"arcnn-hil\.[\w.-]+/(\d+)", str(d.get("schema", "arcnn-hil.x/1")))
            if m is None or int(m.group(1)) > 1:
                self.problems.append(f"{p}: {where}schema {d.get('schema')!r} is not one this program reads "
                                     "(version 1): its figures are read as version 1's and may be wrong")
        self._cache: dict[str, np.ndarray] = {}
        self._config = None
        self._config_error = None

    # -- what it is ------------------------------------------------------------------

    @property
    def meta(self) -> dict:
        return self.summary.get("record", {})

    @property
    def role(self) -> str:
        role = self.meta.get("role")
        if role:
            return role
        # No role in the summary (a damaged or hand-made one): real-time rows carry the loop's
        # timing (a plant record its catch-up), lockstep and direct rows do not.
        return "real-time" if ("late_us" in self.columns or "catch_up_periods" in self.columns) else "sim"

    @property
    def real_time(self) -> bool:
        return self.role != "sim"

    @property
    def transport(self) -> str | None:
        return self.meta.get("transport") or self.summary.get("transport")

    @property
    def controller(self) -> str | None:
        return self.summary.get("controller") or self.meta.get("controller")

    @property
    def case(self) -> int | None:
        case = self.summary.get("case", self.meta.get("case"))
        if case is None and self.config is not None and "plant" in self.role:
            case = self.config.emulator.case
        return case

    @property
    def emulated(self) -> bool:
        """The record holds the plant's truth (lockstep, direct, `run`)."""
        return self.has("true_position_m")

    @property
    def title(self) -> str:
        who = self.controller.upper() if self.controller else self.role
        case = f", case {self.case}" if self.case is not None else ""
        return f"{who}{case} ({self.role}{', ' + self.transport if self.transport else ''})"

    def __len__(self) -> int:
        return len(self.data)

    # -- columns ---------------------------------------------------------------------

    def has(self, name: str) -> bool:
        if name in self.columns:
            return True
        if name == "t":
            return "cycle" in self.columns
        if name in SAME_AS:
            return self.has(SAME_AS[name])
        return name in DERIVED and all(self.has(c) for c in DERIVED[name])

    def column(self, name: str) -> np.ndarray:
        """A column as float64 (``t_ns`` as int64); derived columns computed."""
        got = self._cache.get(name)
        if got is not None:
            return got
        if name in self.columns:
            raw = self.data[name]
            got = raw.astype(np.int64) if name == "t_ns" else raw.astype(np.float64)
        elif name == "t" and self.has(name):
            # t_ns = t0 + cycle·period: the node's (t_ns - t0)·1e-9, bit for bit.
            got = (self.data["cycle"].astype(np.int64) * self.period_ns).astype(np.float64) * 1e-9
        elif name in SAME_AS and self.has(name):
            got = self.column(SAME_AS[name])
        elif name in DERIVED and self.has(name):
            a, b = DERIVED[name]
            got = self.column(a) - self.column(b)
        else:
            raise KeyError(f"{self.path}: no column {name!r}; columns: {list(self.columns)}")
        self._cache[name] = got
        return got

    @property
    def period_ns(self) -> int:
        """The loop period, ns: the configuration's, else what the rows' ``t_ns`` and ``cycle`` say."""
        cfg = self.config
        if cfg is not None:
            return int(round(cfg.loop.period_s * 1e9))
        if "t_ns" in self.columns and "cycle" in self.columns and len(self.data) >= 2:
            t_ns, cycle = self.data["t_ns"].astype(np.int64), self.data["cycle"].astype(np.int64)
            dk = int(cycle[-1] - cycle[0])
            if dk > 0:
                return int(t_ns[-1] - t_ns[0]) // dk
        raise KeyError(f"{self.path}: no loop period (config.yaml: {self.config_error})")

    # -- configuration and CAN log ---------------------------------------------------------

    @property
    def config(self):
        """The record's configuration (``config.yaml``), or None if it cannot be loaded."""
        if self._config is None and self._config_error is None:
            from runtime.config.tree import load_config
            from runtime.errors import ConfigError

            try:
                self._config = load_config(self.path / "config.yaml")
            except (ConfigError, OSError, ValueError) as exc:
                self._config_error = str(exc)
        return self._config

    @property
    def config_error(self) -> str | None:
        _ = self.config
        return self._config_error

    @property
    def can_log_path(self) -> Path | None:
        name = self.meta.get("can_log")
        if name and (self.path / name).is_file():
            return self.path / name
        for n in CAN_NAMES:
            if (self.path / n).is_file():
                return self.path / n
        return None

    @property
    def can_epoch_offset_ns(self) -> int | None:
        off = self.meta.get("can_epoch_offset_ns")
        if off is None:
            off = self.summary.get("record_files", {}).get("can", {}).get("epoch_offset_ns")
        return off

    def frames(self):
        """The CAN log (drivers.canlog.CanLog: frames, torn, error), or None without one.

        A log that ends early (torn, damaged) or holds fewer frames than the
        run wrote is added to :attr:`problems`.
        """
        path = self.can_log_path
        if path is None:
            name = self.meta.get("can_log")
            if name and (self.path / name).exists():  # a FIFO would block the reader
                raise RecordError(f"{self.path / name}: not a regular file")
            if name and self.transport != "direct":  # a direct run has no bus, hence no log
                self.problems.append(f"{self.path / name}: missing (the run's CAN log)")
            return None
        from drivers.canlog import read_frames

        try:
            log = read_frames(path)
        except (OSError, ValueError) as exc:
            raise RecordError(f"{path}: {exc}") from exc
        written = self.summary.get("record_files", {}).get("can", {}).get("frames_written")
        if log.torn:
            self.problems.append(f"{path}: unreadable after frame {len(log.frames)} ({log.error or 'torn tail'}): "
                                 "the frames after it are lost" + (f" ({written} written)" if written else ""))
        elif isinstance(written, int) and written > len(log.frames):
            self.problems.append(f"{path}: {len(log.frames)} of the {written} frames the run wrote are there")
        return log

    def previous(self) -> Path | None:
        name = self.meta.get("previous")
        return (self.path.parent / name) if name else None


# --------------------------------------------------------------------------------------
# DIR/summary.json of `sim --out DIR`


def invocation_info(argv=None) -> dict:
    """Which `sim` invocation wrote a listing entry: an id, its time and its command line."""
    import datetime
    import sys
    import uuid

    now = datetime.datetime.now().astimezone()
    return {"id": uuid.uuid4().hex[:12], "unix": now.timestamp(), "time": now.isoformat(timespec="seconds"),
            "argv": list(sys.argv[1:] if argv is None else argv)}


def merged_listing(out: str | Path, entries: list[dict], keys, invocation: dict | None = None
                   ) -> tuple[list[dict], list[str]]:
    """What ``DIR/summary.json`` lists after a `sim --out DIR` of ``entries`` (``json_records`` of its runs).

    ``keys``: the ``sim --json`` keys (runtime.sim.report.JSON_KEYS, given: that
    module imports this one), read from the summary of a record no listing entry describes.

    Every sim run whose record is in DIR: this invocation's runs, and those an
    earlier one left (a partial rerun replaces only its own runs' records).
    Each entry keeps the ``sim --json`` keys and adds ``record`` (the folder),
    ``record_session`` (the record's session id: ties the entry to that very
    record), ``record_created`` and ``invocation`` (:func:`invocation_info` of the
    invocation that wrote it; None when not known: a listing of an older
    version, or none). An earlier entry is kept only while its record is the
    one it describes (same session), else it is read again from the record's
    own summary. Order: the earlier listing's, each rerun in its old place,
    then this invocation's new runs in their order, then any other record.
    Returns the listing and the records left out (not closed: no metrics), one
    line each.
    """
    from runtime.control.registry import CONTROLLERS

    out = Path(out)
    invocation = invocation_info() if invocation is None else invocation
    records = {p.name: p for p in find_records(out)} if out.is_dir() else {}
    new: dict[str, dict] = {}
    for e in entries:
        name = sim_record_name(e.get("controller"), e.get("case"))
        _, meta = read_summary(records[name]) if name in records else ({}, {})
        new[name] = _listed(e, name, meta, invocation)
    old: dict[str, dict] = {}
    try:
        data = json.loads((out / LISTING_NAME).read_text(encoding="utf-8"))
    except (OSError, ValueError):  # UnicodeDecodeError is a ValueError
        data = None
    for e in data if isinstance(data, list) else []:
        if isinstance(e, dict):
            name = e.get("record")
            if not isinstance(name, str):
                try:
                    name = sim_record_name(e["controller"], int(e["case"]))
                except (KeyError, TypeError, ValueError):
                    continue
            old.setdefault(name, e)
    listing: dict[str, dict] = {}
    left_out: list[str] = []

    def earlier(name: str) -> dict | None:
        summary, meta = read_summary(records[name])
        if meta.get("role") != "sim":
            return None  # not a sim run's record
        e = old.get(name)
        if e is not None and e.get("record_session") and e.get("record_session") == meta.get("session"):
            return e
        if "closed_unix" not in meta or "steady_max_error_m" not in summary:
            left_out.append(f"{records[name]}: the record was not closed (its run was killed): not listed")
            return None
        # Read again from the record: which invocation wrote it is not known.
        return _listed({k: summary.get(k) for k in keys}, name, meta, None)

    for name in old:
        if name in new:
            listing[name] = new[name]
        elif name in records:
            e = earlier(name)
            if e is not None:
                listing[name] = e
    for name, e in new.items():
        listing.setdefault(name, e)
    order = {c: i for i, c in enumerate(CONTROLLERS)}

    def canonical(name: str):  # as `sim --controller all --case all` orders its runs
        ctrl, _, case = name.rpartition("_case")
        return (int(case) if case.isdigit() else 1 << 30, order.get(ctrl, len(order)), name)

    rest = sorted((n for n in records if n not in listing and n not in old), key=canonical)
    for name in rest:
        e = earlier(name)
        if e is not None:
            listing[name] = e
    return list(listing.values()), left_out


def _listed(values: dict, name: str, meta: dict, invocation: dict | None) -> dict:
    """A listing entry: a run's ``sim --json`` values, then which record (``meta``: its ``record``
    section) and which invocation it is of."""
    return dict(values, record=name, record_session=meta.get("session"), record_created=meta.get("created"),
                invocation=invocation)


def write_listing(out: str | Path, entries: list[dict], keys, invocation: dict | None = None
                  ) -> tuple[Path, list[str]]:
    """Write :func:`merged_listing` to ``DIR/summary.json``; returns the path and the records left out.

    `sim --out` calls it as ``write_listing(out, json_records(metrics), JSON_KEYS)``.
    """
    from runtime.record.signals import write_json_atomic

    listing, left_out = merged_listing(out, entries, keys, invocation)
    return write_json_atomic(Path(out) / LISTING_NAME, listing), left_out


def load_record(path: str | Path) -> Record:
    return Record(path)


def steady_start_s(rec: Record) -> float | None:
    cfg = rec.config
    if cfg is None:
        return None
    return cfg.sim.steady_start_s


def finite_or_none(x):
    return None if x is None or (isinstance(x, float) and not math.isfinite(x)) else x


def write_direct_record(cfg, result) -> Path:
    """The record of a direct-transport run (no bus: no CAN log), from its signal table.

    The controller's view is its input, the sensor sample, which the direct
    loop does not keep: ``position_m`` ... ``p2_pa`` are NaN there, and so are
    the reference's derivatives.
    """
    from runtime.control.registry import make_controller
    from runtime.node.recorder import POSITION_BITS, TRUTH_BITS, keep_bits, record_columns, splitter

    ctrl = make_controller(cfg, result.controller)
    columns, dtypes = record_columns(ctrl, truth=True)
    n = len(result.signals)
    rec = SimRecording(cfg, result.controller, result.case, "direct", columns, dtypes, n)
    period_ns = int(round(cfg.loop.period_s * 1e9))
    col = result.column
    # The direct loop keeps the truth only: position_m is the true position there
    # (sensor_error_m 0), the other measurements NaN.
    err, y, u = col("error_m"), col("position_m"), col("command_v")
    truth = [col(c) for c in ("velocity_m_s", "p1_pa", "p2_pa", "valve_input_v", "disturbance_true")]
    own = [col(c) for c in ctrl.signal_names if c not in SAME_AS]
    nan = math.nan
    c_pos, c_truth = splitter(POSITION_BITS), splitter(TRUTH_BITS)  # as CycleRecorder.row stores them
    for k in range(n):
        rec.put((k * period_ns, k, k + 1, 3, 0, 0, 1, 1, float(err[k]), nan, nan, nan, keep_bits(float(y[k]), c_pos),
                 nan, nan, nan, float(u[k]), *(float(c[k]) for c in own), 0.0,
                 *(keep_bits(float(c[k]), c_truth) for c in truth)))
    return rec.close(result.metrics)
