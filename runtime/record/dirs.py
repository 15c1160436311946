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
asked to keep (the segment being written), nor one another live process is
writing (:func:`being_written`: not closed, and its ``record.owner`` alive
or impossible to tell).  Age is the time in the name
(local time, one-second resolution), ties broken by name; in the hour a
daylight-saving change repeats, two records may be taken out of order.

Staging folders.  A daemon opens its next segment's writers ahead of time in
``base/.staging-<session>-<n>/`` (runtime/rt/recording.py) and renames the
files into a record folder once the loop has switched to them.  Each staging
folder holds an owner file, ``.owner.json`` (:func:`write_staging_owner`):
who made it (pid, the process's start time from ``/proc/PID/stat`` field 22,
the boot id, the pid namespace, the machine) and what record it is to become
(session, segment, name, previous segment, columns, ...), beside a copy of
the configuration (``.config.yaml``: hidden, so the folder is no record) and
the layout files.  :func:`sweep_staging` (a daemon's start-up) deals with the
folders whose owner is provably dead (:func:`owner_state`): one that holds
data (signal rows or CAN frames: the owner was killed after the loop had
switched to it, before it was named) becomes a record folder like any other,
marked ``record.recovered`` (no ``closed_unix``: it reads as killed); one that
holds none is removed.  A folder whose owner is alive, or cannot be told
(no owner file, another machine, another pid namespace), is never touched.
"""
from __future__ import annotations

import datetime
import fcntl
import json
import lzma
import os
import re
import socket
import shutil
import stat
import time
import uuid
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

from runtime.record.signals import Summary, write_json_atomic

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
    "STAGING_PREFIX",
    "OWNER_NAME",
    "STAGED_CONFIG_NAME",
    "Swept",
    "process_identity",
    "owner_state",
    "write_staging_owner",
    "staging_dirs",
    "staging_holds_data",
    "sweep_staging",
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
            # Who writes it: retention leaves a record alone while its writer lives (another daemon's).
            "owner": process_identity(),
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
    me = None
    for rec in record_dirs(base):
        if total <= max_total_bytes:
            break
        if rec.resolve() in kept:
            continue
        if me is None:
            me = process_identity()
        if being_written(rec, me):
            continue
        size = dir_size(rec)
        shutil.rmtree(rec, ignore_errors=True)
        if rec.exists():
            continue  # could not remove (permissions): nothing gained
        total -= size
        removed.append(Removed(rec, size))
    return removed


def read_summary(rec: str | os.PathLike) -> tuple[dict, dict]:
    """A record folder's ``summary.json`` and its ``record`` section; ``({}, {})`` when it is missing,
    unreadable or not a JSON object (a record being made, or a damaged one)."""
    try:
        summary = json.loads((Path(rec) / SUMMARY_NAME).read_text(encoding="utf-8"))
    except (OSError, ValueError):  # UnicodeDecodeError is a ValueError
        return {}, {}
    if not isinstance(summary, dict):
        return {}, {}
    meta = summary.get("record")
    return summary, (meta if isinstance(meta, dict) else {})


def being_written(rec: str | os.PathLike, me: Mapping[str, Any] | None = None) -> bool:
    """True if ``rec`` may still be written: not closed, not recovered, and its writer
    (``record.owner``) alive or impossible to tell (another machine, another pid namespace).

    A record of another daemon sharing the base (a ``control`` and a ``plant``
    given the same ``--record``) is then never removed by this one's retention.
    Records without an owner (written before it was recorded) and damaged
    summaries read as not being written, as before.
    """
    _, meta = read_summary(rec)
    if not meta or "closed_unix" in meta or meta.get("recovered"):
        return False
    owner = meta.get("owner")
    if not isinstance(owner, dict):
        return False
    return owner_state(owner, me)[0] != "dead"


# --------------------------------------------------------------------------------------
# Staging folders: their owner, and what is done with them once it is dead

STAGING_PREFIX = ".staging-"
OWNER_NAME = ".owner.json"
STAGED_CONFIG_NAME = ".config.yaml"  # hidden: a staging folder must not look like a record (find_records)
OWNER_SCHEMA = "arcnn-hil.staging-owner/1"


def _read_text(path: str) -> str | None:
    try:
        with open(path, encoding="ascii", errors="replace") as fh:
            return fh.read().strip() or None
    except OSError:
        return None


def _stat_fields(pid: int, proc: str = "/proc") -> list[bytes]:
    """``/proc/PID/stat`` from field 3 (state) on (FileNotFoundError: no such process)."""
    with open(f"{proc}/{pid}/stat", "rb") as fh:  # FileNotFoundError: no such process
        raw = fh.read()
    # Field 2, the command name, is in parentheses and may itself hold spaces and ')'.
    return raw[raw.rindex(b")") + 2:].split()


def _start_time(fields: list[bytes]) -> int:
    """Field 22 of ``/proc/PID/stat`` (the process's start, clock ticks after boot) of :func:`_stat_fields`."""
    return int(fields[19])


def process_identity(pid: int | None = None, proc: str = "/proc") -> dict:
    """Who a process is, beyond its pid: what an owner file records and :func:`owner_state` checks.

    ``start_time`` is field 22 of ``/proc/PID/stat`` (clock ticks after boot): a
    pid the kernel gave to another process since has another one.  ``boot_id``
    changes at every boot; ``pid_ns`` tells pid namespaces apart; ``machine``
    (``/etc/machine-id``) and ``host`` tell machines apart (a records folder on a
    shared file system).  Fields that cannot be read are None.
    """
    pid = os.getpid() if pid is None else int(pid)
    try:
        start = _start_time(_stat_fields(pid, proc))
    except (OSError, ValueError, IndexError):
        start = None
    try:
        pid_ns = os.readlink(f"{proc}/{pid}/ns/pid")
    except OSError:
        pid_ns = None
    return {"pid": pid, "start_time": start, "boot_id": _read_text(f"{proc}/sys/kernel/random/boot_id"),
            "pid_ns": pid_ns, "machine": _read_text("/etc/machine-id"), "host": socket.gethostname() or None}


def owner_state(owner: Mapping[str, Any], me: Mapping[str, Any] | None = None,
                proc: str = "/proc") -> tuple[str, str]:
    """``("alive" | "dead" | "unknown", why)`` of the process an owner file names.

    ``dead`` only when it is provable: the owner's boot is over (another boot id
    on the same machine), no process has its pid, the process with its pid
    started at another time (a reused pid) or is a zombie.  ``unknown``: fields
    missing, another machine (a shared folder), another pid namespace (its pid
    means another process here).  ``me``: this process's
    :func:`process_identity` (given by tests).
    """
    me = process_identity(proc=proc) if me is None else me
    pid, start = owner.get("pid"), owner.get("start_time")
    if not isinstance(pid, int) or isinstance(pid, bool) or pid <= 0 or not isinstance(start, int):
        return "unknown", "the owner file names no pid and start time"

    def same(key: str) -> bool | None:
        a, b = owner.get(key), me.get(key)
        return None if not a or not b else a == b

    same_machine = same("machine")
    if same_machine is None:
        same_machine = same("host")
    if same_machine is False:
        return "unknown", f"made on another machine ({owner.get('host')}): its processes cannot be seen from here"
    if same("boot_id") is False:
        if same_machine:
            return "dead", f"pid {pid} ran in an earlier boot ({owner.get('boot_id')})"
        return "unknown", "made in another boot, and the machine cannot be told"
    if same("pid_ns") is False:
        return "unknown", f"made in another pid namespace ({owner.get('pid_ns')}): pid {pid} is another process here"
    try:
        fields = _stat_fields(pid, proc)
    except FileNotFoundError:
        if os.path.exists(f"{proc}/self/stat"):
            return "dead", f"no process {pid} runs"
        return "unknown", f"{proc} cannot be read"
    except (OSError, ValueError) as exc:
        return "unknown", f"{proc}/{pid}/stat: {exc}"
    try:
        state, now_start = fields[0], _start_time(fields)
    except (IndexError, ValueError):
        return "unknown", f"{proc}/{pid}/stat cannot be parsed"
    if now_start != start:
        return "dead", f"pid {pid} is another process now (started at tick {now_start}, the owner at {start})"
    if state in (b"Z", b"X"):
        return "dead", f"process {pid} has exited (a zombie)"
    return "alive", f"process {pid} runs"


def write_staging_owner(folder: str | os.PathLike, record: Mapping[str, Any] | None = None,
                        identity: Mapping[str, Any] | None = None) -> Path:
    """``folder/.owner.json``: this process (:func:`process_identity`) and the record the folder becomes.

    ``record``: the ``record`` section of the segment's ``summary.json`` as far
    as it is known (``session``, ``segment``, ``name``, ``previous``,
    ``can_format``, ``version``, ``role``, ``columns``, ...).
    """
    path = Path(folder) / OWNER_NAME
    write_json_atomic(path, {"schema": OWNER_SCHEMA, "owner": dict(identity or process_identity()),
                             "made_unix": time.time(), "record": _plain(dict(record or {}))})
    return path


def staging_dirs(base: str | os.PathLike) -> list[Path]:
    """The staging folders directly under ``base`` (sorted by name)."""
    try:
        entries = list(os.scandir(base))
    except (FileNotFoundError, NotADirectoryError):
        return []
    return sorted(Path(e.path) for e in entries
                  if e.name.startswith(STAGING_PREFIX) and e.is_dir(follow_symlinks=False))


def _can_logs(folder: Path) -> list[Path]:
    """Where a folder's CAN log may be, one path a format (:data:`CAN_FORMATS`)."""
    return [folder / f"{CAN_STEM}.{fmt}" for fmt in CAN_FORMATS]


def _signal_rows_present(path: Path) -> bool:
    """Anything after the signal log's stream 0 (the NPY header): rows, or a torn part of them."""
    try:
        size = path.stat().st_size
        with open(path, "rb") as fh:
            head = fh.read(64 * 1024)
    except OSError:
        return False
    dec = lzma.LZMADecompressor(format=lzma.FORMAT_XZ)
    try:
        dec.decompress(head)
    except lzma.LZMAError:
        return size > 0  # not the writer's header: keep it, whatever it is
    if not dec.eof:
        return False  # killed while writing the header: no row
    return bool(dec.unused_data.strip(b"\x00")) or size > len(head)


def staging_holds_data(folder: str | os.PathLike) -> bool:
    """A signal log with anything past its header, or a CAN log that is not empty.

    A CAN log's writer writes nothing before its first frame (drivers.canlog),
    the signal log's its header (stream 0) at once.
    """
    folder = Path(folder)
    if _signal_rows_present(folder / SIGNALS_NAME):
        return True
    for p in _can_logs(folder):
        try:
            if p.is_file() and p.stat().st_size > 0:
                return True
        except OSError:
            continue
    return False


class Swept(NamedTuple):
    path: Path      # the staging folder
    action: str     # "recovered", "removed" or "left"
    why: str        # the owner's state, in words
    record: Path | None = None  # the record folder a recovered one became
    bytes: int = 0


def sweep_staging(base: str | os.PathLike, me: Mapping[str, Any] | None = None,
                  proc: str = "/proc") -> list[Swept]:
    """Deal with the staging folders under ``base`` whose owner is provably dead (see the module doc).

    Returns one :class:`Swept` per staging folder, for the caller's journal.
    Two processes sweeping at once do not both act on a folder: the owner file
    is locked (``flock``) while its folder is dealt with.
    """
    me = process_identity(proc=proc) if me is None else me
    out: list[Swept] = []
    for d in staging_dirs(base):
        owner_path = d / OWNER_NAME
        try:
            fd = os.open(owner_path, os.O_RDONLY | os.O_CLOEXEC)
        except FileNotFoundError:
            out.append(Swept(d, "left", "no owner file (made by an older version, or being made now): its "
                                        "owner cannot be told, so it is left alone"))
            continue
        except OSError as exc:
            out.append(Swept(d, "left", f"owner file unreadable ({exc.strerror or exc}): left alone"))
            continue
        try:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                out.append(Swept(d, "left", "another process is dealing with it"))
                continue
            try:
                if os.fstat(fd).st_ino != os.stat(owner_path).st_ino:
                    continue  # replaced meanwhile (its owner rewrote it): next time
            except FileNotFoundError:
                continue  # another sweeper finished it before the lock was ours
            try:
                with os.fdopen(os.dup(fd), encoding="utf-8") as fh:
                    doc = json.load(fh)
                owner = doc["owner"]
                if not isinstance(owner, dict):
                    raise TypeError("owner is not an object")
            except (OSError, ValueError, KeyError, TypeError) as exc:
                out.append(Swept(d, "left", f"owner file damaged ({exc}): left alone"))
                continue
            state, why = owner_state(owner, me, proc)
            if state != "dead":
                out.append(Swept(d, "left", f"owner {state}: {why}"))
                continue
            size = dir_size(d)
            if staging_holds_data(d):
                rec = _recover(d, doc)
                out.append(Swept(d, "recovered", why, rec, size))
            else:
                shutil.rmtree(d, ignore_errors=True)
                if d.exists():
                    out.append(Swept(d, "left", f"{why}; could not be removed", None, size))
                else:
                    out.append(Swept(d, "removed", why, None, size))
        finally:
            os.close(fd)
    return out


def _recover(folder: Path, doc: Mapping[str, Any]) -> Path:
    """Make a dead owner's staging folder with data a record folder (see the module doc)."""
    meta = doc.get("record") if isinstance(doc.get("record"), dict) else {}
    data = [p for p in (folder / SIGNALS_NAME, *_can_logs(folder)) if p.is_file()]
    # Stamped with the last write to its logs: about when its owner died, after the segment before it.
    last = max((p.stat().st_mtime for p in data), default=time.time())
    name = meta.get("name") if isinstance(meta.get("name"), str) and _NAME_RE.match(meta["name"]) else "recovered"
    fmt = meta.get("can_format") if meta.get("can_format") in CAN_FORMATS else "blf"
    segment = meta.get("segment") if isinstance(meta.get("segment"), int) else 0
    previous = meta.get("previous") if isinstance(meta.get("previous"), str) else None
    rec = RecordDir.create(folder.parent, name, version=meta.get("version"), can_format=fmt, now=last,
                           session=meta.get("session") if isinstance(meta.get("session"), str) else None,
                           segment=segment, reason="recovered", previous=previous)
    extra = {k: v for k, v in meta.items() if k not in ("session", "segment", "name", "previous", "can_format",
                                                         "version")}
    extra["recovered"] = {
        "from": folder.name, "owner": doc.get("owner"), "recovered_unix": time.time(),
        "by_pid": os.getpid(),
        "note": "the segment its owner was writing when it died, before it was named: the reason it was "
                "cut (arming or interval) is not known; no end-of-run figures"}
    extra["incomplete"] = True
    rec.summary.write(record=extra)
    # The logs first, the owner file last: a sweeper killed half-way leaves a staging folder
    # that still names its (dead) owner, and is dealt with again.
    for p in data:
        os.rename(p, rec.path / p.name)
    for p in sorted(folder.iterdir()):
        if p.name == OWNER_NAME or not p.is_file():
            continue
        os.rename(p, rec.path / (CONFIG_NAME if p.name == STAGED_CONFIG_NAME else p.name))
    shutil.rmtree(folder, ignore_errors=True)
    if previous:  # the segment before it names it, as a rotation would have
        summary, prev_meta = read_summary(folder.parent / previous)
        if isinstance(summary.get("record"), dict) and not prev_meta.get("next"):
            try:
                Summary(folder.parent / previous / SUMMARY_NAME, summary).write(record={"next": rec.path.name})
            except (OSError, ValueError):
                pass
    return rec.path
