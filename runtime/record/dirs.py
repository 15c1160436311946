"""Record directories: one folder per run (or per segment of a long-running daemon).

Layout of a record (``runs/2026-12-16T15-30-00_control/``)::

    config.yaml       the resolved configuration; first line "# arcnn-hil <version> ..."
    can.blf           every frame sent and received (drivers.canlog; .asc/.log/.csv by choice)
    signals.npy.xz    one row per cycle (runtime.record.signals)
    summary.json      metrics and loop statistics; "record": what this folder is

Pure file-system logic: no writers are opened here -- the caller opens a
:class:`~drivers.canlog.CanRecorder` on :attr:`RecordDir.can_log_path` and a
:class:`~runtime.record.signals.SignalWriter` on :attr:`RecordDir.signal_log_path`.

Segments.  A daemon that runs for weeks writes a sequence of records of one
*session*: a new one at each arming and every N minutes
(:meth:`RecordDir.rotation_due`, :meth:`RecordDir.rotate`).  Each segment is
a complete record with the same layout (its own copy of ``config.yaml``), so
``report``, ``replay`` and retention work on any of them alone;
``summary.json["record"]`` links them (``session``, ``segment``, ``reason``,
``previous``).

In a daemon (housekeeping thread, not the loop)::

    rec = RecordDir.create(default_base("runs"), "control", config=cfg_dict, version=__version__)
    ...                                   # open the writers on rec's paths
    if armed_edge or rec.rotation_due(segment_interval_s):
        ...                               # close the writers
        rec = rec.rotate("arming" if armed_edge else "interval", **segment_summary)
        ...                               # open the writers on the new paths
        for r in enforce_retention(rec.base, max_total_bytes, keep=[rec.path]):
            log.info("retention: removed %s (%d bytes)", r.path, r.bytes)

Retention.  :func:`enforce_retention` removes whole records, oldest first,
until the total size of everything under the base directory is within the
limit, and returns what it removed for the journal.  It only ever removes
directories that are records by name (``YYYY-MM-DDTHH-MM-SS_name``) *and*
content (a ``config.yaml`` or ``summary.json`` in them), never one it was
asked to keep (the segment being written).  Age is the time in the name
(local time, one-second resolution), ties broken by name; in the hour a
daylight-saving change repeats, two records may be taken out of order.
"""
from __future__ import annotations

import datetime
import os
import re
import shutil
import stat
import time
import uuid
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

from runtime.record.signals import Summary

__all__ = [
    "RecordDir",
    "Removed",
    "default_base",
    "record_dirs",
    "dir_size",
    "enforce_retention",
    "STAMP_FORMAT",
    "CONFIG_NAME",
    "SUMMARY_NAME",
    "SIGNALS_NAME",
    "CAN_FORMATS",
]

STAMP_FORMAT = "%Y-%m-%dT%H-%M-%S"
CONFIG_NAME = "config.yaml"
SUMMARY_NAME = "summary.json"
SIGNALS_NAME = "signals.npy.xz"
CAN_STEM = "can"
CAN_FORMATS = ("blf", "asc", "log", "csv")  # drivers.canlog.FORMATS, without importing python-can

_STAMP_RE = re.compile(r"^(\d{4}-\d{2}-\d{2}T\d{2}-\d{2}-\d{2})_(.+)$")
_NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._+-]*$")


def _plain(obj: Any) -> Any:
    """Tuples to lists, mappings to dicts, recursively: what yaml.safe_dump can write."""
    if isinstance(obj, Mapping):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    if hasattr(obj, "item") and not isinstance(obj, (str, bytes)):  # numpy scalar
        return obj.item()
    return obj


@dataclass
class RecordDir:
    """One record folder (see the module doc). Make it with :meth:`create`."""

    path: Path
    base: Path
    name: str
    session: str
    segment: int = 0
    can_format: str = "blf"
    created_unix: float = 0.0
    config: dict | None = None
    version: str | None = None
    summary: Summary = field(init=False)

    def __post_init__(self) -> None:
        self.summary = Summary(self.path / SUMMARY_NAME)

    # -- creation ----------------------------------------------------------------------

    @classmethod
    def create(
        cls,
        base: str | os.PathLike,
        name: str | None = None,
        *,
        config: Mapping[str, Any] | None = None,
        version: str | None = None,
        can_format: str = "blf",
        stamp: bool = True,
        now: float | None = None,
        session: str | None = None,
        segment: int = 0,
        reason: str = "start",
        previous: str | None = None,
    ) -> RecordDir:
        """Make ``base/<local time>_<name>/`` (``stamp=False``: ``base/<name>/``) and its files.

        ``name`` defaults to ``run``; a folder of that name already there gets
        ``-2``, ``-3``, ... appended.  Writes ``config.yaml`` when ``config``
        is given and a first ``summary.json`` (the ``record`` section).
        """
        name = name or "run"
        if not _NAME_RE.match(name):
            raise ValueError(f"record name {name!r}: use letters, digits and . _ + - (not first)")
        fmt = can_format.lower().lstrip(".")
        if fmt not in CAN_FORMATS:
            raise ValueError(f"record CAN format {can_format!r} is not one of {list(CAN_FORMATS)}")
        base = Path(base)
        base.mkdir(parents=True, exist_ok=True)
        now = time.time() if now is None else now
        stem = f"{datetime.datetime.fromtimestamp(now).strftime(STAMP_FORMAT)}_{name}" if stamp else name
        path, k = base / stem, 1
        while True:
            try:
                path.mkdir()
                break
            except FileExistsError:
                k += 1
                path = base / f"{stem}-{k}"
        rec = cls(path=path, base=base, name=name, session=session or uuid.uuid4().hex[:12], segment=segment,
                  can_format=fmt, created_unix=now, config=None if config is None else _plain(config),
                  version=version)
        if config is not None:
            rec.write_config(config, version)
        rec.summary.write(record={
            "session": rec.session, "segment": segment, "reason": reason, "previous": previous,
            "name": name, "created_unix": now,
            "created": datetime.datetime.fromtimestamp(now).astimezone().isoformat(timespec="seconds"),
            "version": version, "can_log": rec.can_log_path.name, "signal_log": rec.signal_log_path.name,
        })
        return rec

    # -- files -------------------------------------------------------------------------

    @property
    def config_path(self) -> Path:
        return self.path / CONFIG_NAME

    @property
    def can_log_path(self) -> Path:
        return self.path / f"{CAN_STEM}.{self.can_format}"

    @property
    def signal_log_path(self) -> Path:
        return self.path / SIGNALS_NAME

    @property
    def summary_path(self) -> Path:
        return self.path / SUMMARY_NAME

    def write_config(self, config: Mapping[str, Any], version: str | None) -> Path:
        """``config.yaml``: the mapping as YAML under a comment line naming the program version.

        The version is a comment, not a key, so the file loads with the
        project's ``load_config`` as it is (unknown keys are refused there).
        """
        import yaml

        self.config = _plain(config)
        self.version = version
        text = (f"# arcnn-hil {version or 'unknown'}: resolved configuration of this record, "
                f"written {datetime.datetime.fromtimestamp(self.created_unix).astimezone().isoformat(timespec='seconds')}\n")
        text += yaml.safe_dump(self.config, sort_keys=False, default_flow_style=False, allow_unicode=True)
        tmp = self.config_path.with_name(f".{CONFIG_NAME}.tmp")
        tmp.write_text(text, encoding="utf-8")
        os.replace(tmp, self.config_path)
        return self.config_path

    @staticmethod
    def config_version(path: str | os.PathLike) -> str | None:
        """The program version named in a record's ``config.yaml`` first line."""
        p = Path(path)
        if p.is_dir():
            p = p / CONFIG_NAME
        with open(p, encoding="utf-8") as fh:
            first = fh.readline()
        m = re.match(r"#\s*arcnn-hil\s+(\S+?):", first)
        return m.group(1) if m else None

    # -- segments ----------------------------------------------------------------------

    def age_s(self, now: float | None = None) -> float:
        return (time.time() if now is None else now) - self.created_unix

    def rotation_due(self, interval_s: float | None, now: float | None = None) -> bool:
        """True once this segment is ``interval_s`` old (None or <= 0: never)."""
        return bool(interval_s) and interval_s > 0 and self.age_s(now) >= interval_s

    def close(self, **summary: Any) -> Path:
        """Final ``summary.json`` of this segment (the caller's keys, plus the end time)."""
        now = time.time()
        return self.summary.write(summary, record={
            "closed_unix": now,
            "closed": datetime.datetime.fromtimestamp(now).astimezone().isoformat(timespec="seconds")})

    def rotate(self, reason: str = "interval", *, now: float | None = None, **summary: Any) -> RecordDir:
        """Close this segment (its summary gets ``summary`` and ``next``) and make the next one.

        ``reason``: ``"arming"``, ``"interval"``, ... (journal it).  The next
        segment has the same session, base, name, CAN format and configuration.
        The caller closes its writers on this segment before and opens them on
        the returned one after.
        """
        nxt = RecordDir.create(self.base, self.name, config=self.config, version=self.version,
                               can_format=self.can_format, now=now, session=self.session,
                               segment=self.segment + 1, reason=reason, previous=self.path.name)
        self.summary.update(record={"next": nxt.path.name})
        self.close(**summary)
        return nxt


def default_base(fallback: str | os.PathLike = "runs", env: Mapping[str, str] = os.environ) -> Path:
    """Where records go: ``$STATE_DIRECTORY/records`` under systemd (``StateDirectory=``), else ``fallback``.

    systemd may list several state directories separated by ``:``; the first is used.
    """
    state = env.get("STATE_DIRECTORY", "")
    first = state.split(":")[0]
    return Path(first) / "records" if first else Path(fallback)


# --------------------------------------------------------------------------------------
# Retention


class Removed(NamedTuple):
    path: Path
    bytes: int


def dir_size(path: str | os.PathLike) -> int:
    """Bytes of the regular files under ``path`` (symlinks not followed)."""
    total = 0
    for root, _dirs, files in os.walk(path):
        for f in files:
            try:
                st = os.lstat(os.path.join(root, f))
            except OSError:
                continue  # removed meanwhile
            if stat.S_ISREG(st.st_mode):
                total += st.st_size
    return total


def record_dirs(base: str | os.PathLike) -> list[Path]:
    """The records directly under ``base``, oldest first (see the module doc for "record")."""
    base = Path(base)
    found = []
    try:
        entries = list(os.scandir(base))
    except FileNotFoundError:
        return []
    for entry in entries:
        m = _STAMP_RE.match(entry.name)
        if not m or not entry.is_dir(follow_symlinks=False):
            continue
        p = Path(entry.path)
        if (p / CONFIG_NAME).is_file() or (p / SUMMARY_NAME).is_file():
            found.append((m.group(1), entry.name, p))
    found.sort()
    return [p for _, _, p in found]


def enforce_retention(base: str | os.PathLike, max_total_bytes: int | None,
                      keep: Iterable[str | os.PathLike] = ()) -> list[Removed]:
    """Remove the oldest records under ``base`` until everything there is <= ``max_total_bytes``.

    Returns what was removed (path and bytes), oldest first, for the caller
    to journal.  ``keep``: records never removed (the one being written).
    Files that are not records count towards the total but are never touched,
    so the limit may stay exceeded; the caller sees that from :func:`dir_size`.
    """
    if not max_total_bytes or max_total_bytes <= 0:
        return []
    base = Path(base)
    kept = {Path(k).resolve() for k in keep}
    total = dir_size(base)
    removed: list[Removed] = []
    for rec in record_dirs(base):
        if total <= max_total_bytes:
            break
        if rec.resolve() in kept:
            continue
        size = dir_size(rec)
        shutil.rmtree(rec, ignore_errors=True)
        if rec.exists():
            continue  # could not remove (permissions): nothing gained
        total -= size
        removed.append(Removed(rec, size))
    return removed
