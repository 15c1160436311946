"""Run records of simulated runs, and reading any record (sim or real time) back.

Writing: ``sim --out DIR`` gives every run its own record, ``DIR/<controller>_case<N>/``
(config.yaml with the layout files, can.blf of the controller node's link in
lockstep, signals.npy.xz, summary.json with the run's ``sim --json`` metrics),
plus ``DIR/summary.json``, the list ``sim --json`` prints.  The writers'
rings are sized for the whole run, so a simulated record never drops a row
or a frame however far the writer threads fall behind.

Reading: :func:`load_record` gives a :class:`Record` (columns as float64
arrays, derived columns, the configuration, the summary, the CAN frames);
:func:`find_records` lists the records in a directory.
"""
from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import numpy as np

from runtime.node.recorder import DERIVED, SAME_AS, significant_bits

SIGNALS_NAME = "signals.npy.xz"
CAN_NAMES = ("can.blf", "can.asc", "can.log", "can.csv")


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
    return p.is_dir() and (p / SIGNALS_NAME).is_file() and ((p / "summary.json").is_file()
                                                            or (p / "config.yaml").is_file())


def find_records(path: str | Path) -> list[Path]:
    """``path`` itself when it is a record, else the records directly inside it (sorted)."""
    p = Path(path)
    if is_record(p):
        return [p]
    if not p.is_dir():
        return []
    return sorted(c for c in p.iterdir() if is_record(c))


class Record:
    """One record read back: signals, summary, configuration, CAN log."""

    def __init__(self, path: str | Path):
        from runtime.record.reader import read_records

        self.path = Path(path)
        try:
            self.summary = json.loads((self.path / "summary.json").read_text(encoding="utf-8"))
        except (OSError, ValueError):
            self.summary = {}
        log = read_records(self.path / SIGNALS_NAME)
        self.data = log.records
        self.header_rows = log.header_rows
        self.torn_bytes = log.torn_bytes
        self.columns = tuple(self.data.dtype.names or ())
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
        return "sim" if "steady_max_error_m" in self.summary else "real-time"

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
        """The CAN log (drivers.canlog.CanLog: frames, torn, error), or None without one."""
        path = self.can_log_path
        if path is None:
            return None
        from drivers.canlog import read_frames

        return read_frames(path)

    def previous(self) -> Path | None:
        name = self.meta.get("previous")
        return (self.path.parent / name) if name else None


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
