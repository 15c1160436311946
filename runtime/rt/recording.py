"""Run records of the real-time daemons (`run`, `control`, `plant`): set-up, segments, retention.

A :class:`LoopRecording` owns the record folder of the segment being written
(runtime.record.dirs.RecordDir), its signal log writer (runtime.record.signals) and the
CAN log tap on the node's link (drivers.canlog).  Who does what:

- the loop thread calls :meth:`LoopRecording.put` once per cycle (one
  ``pack_into`` into a preallocated ring, never blocks; a full ring drops the
  row and counts it) and :meth:`LoopRecording.before_cycle`, which switches
  to the next segment when one is due -- attribute assignments only, so the
  cut falls between two cycles and no row or frame is written twice or lost;
- the writer threads compress and write (off the loop, GIL released in lzma);
- the housekeeping thread calls :meth:`LoopRecording.tick` once a second: it
  opens the spare segment's writers in a staging folder ahead of time (file
  I/O never on the loop), names the segment once the loop has switched to
  it (``RecordDir.rotate``: config, summary, links to the previous one),
  closes the previous one, enforces the retention limit, and journals queue
  overflows and removals.

Staging folders left by a daemon that was killed (SIGKILL, a power cut) are
dealt with when a daemon starts on the same base (runtime.record.dirs.sweep_staging):
each names its owner (pid, process start time, boot id), and only one whose
owner is provably dead is touched -- recovered as a record marked
``recovered`` when it holds rows or frames, removed when it is empty.

Segments: a new one when the node is armed again (the cut is made before the
first cycle in which arming is possible, so a segment holds its arming and
the controller's reset: it replays on its own), and every
``record.segment_minutes`` (such a segment replays together with the ones
before it, back to the arming: ``arcnn-hil replay`` follows the links).
"""
from __future__ import annotations

import itertools
import logging
import os
import shutil
import time
from pathlib import Path

from drivers.canlog import CanRecorder
from runtime.config.snapshot import copy_layout_files, program_version, record_config
from runtime.control.supervisor import State
from runtime.errors import ConfigError
from runtime.record.dirs import (CONFIG_NAME, STAGED_CONFIG_NAME, STAGING_PREFIX, RecordDir, dir_size,
                                 enforce_retention, process_identity, sweep_staging, write_staging_owner)
from runtime.record.signals import SignalWriter

log = logging.getLogger("arcnn-hil")

RECORD_DIR_ENV = "ARCNN_HIL_RECORD_DIR"
_staging_ids = itertools.count(1)


def under_systemd(env=os.environ) -> bool:
    return bool(env.get("INVOCATION_ID") or env.get("STATE_DIRECTORY"))


def records_base(cfg, override: str | None = None, env=os.environ) -> Path:
    """Where a daemon's records go: ``--record DIR``, ``record.dir``, ``$STATE_DIRECTORY/records``
    under systemd, ``$ARCNN_HIL_RECORD_DIR``, else ``./runs``."""
    if override:
        return Path(override)
    if cfg.record.dir:
        return Path(cfg.record.dir)
    state = env.get("STATE_DIRECTORY", "").split(":")[0]
    if state:
        return Path(state) / "records"
    if env.get(RECORD_DIR_ENV):
        return Path(env[RECORD_DIR_ENV])
    if env.get("INVOCATION_ID"):
        # A unit's working directory is / (read-only under ProtectSystem=): say so, not a traceback.
        raise ConfigError("record.dir", "running under systemd without StateDirectory=: give the unit a "
                          "StateDirectory=, set record.dir, or pass --no-record")
    return Path("runs")


class _Segment:
    """The writers of one segment, and where they are (a staging folder until named)."""

    def __init__(self, cfg, folder: Path, columns, dtypes, link, can_format: str):
        rc = cfg.record
        self.folder = folder
        self.signals = SignalWriter(folder / "signals.npy.xz", columns, dtypes, capacity_rows=rc.signal_queue_rows,
                                    flush_interval_s=rc.flush_interval_s, poll_s=min(0.1, rc.flush_interval_s))
        self.can = None
        if link is not None:
            self.can = CanRecorder(folder / f"can.{can_format}", channel=link.channel, fd=link.cfg.fd,
                                   capacity=rc.can_queue_frames, clock_ns=link.clock_ns,
                                   flush_interval_s=rc.flush_interval_s, poll_s=min(0.1, rc.flush_interval_s))
        self.rec: RecordDir | None = None
        self.armed_seen = False
        self.first_cycle_mono = None

    def move_into(self, rec: RecordDir) -> None:
        """Move the staged files into the named record folder (the writers keep their descriptors)."""
        for w in (self.signals, self.can):
            if w is None:
                continue
            target = rec.path / w.path.name
            os.rename(w.path, target)
            w.path = target
        if self.folder != rec.path:
            shutil.rmtree(self.folder, ignore_errors=True)
        self.folder = rec.path
        self.rec = rec

    def stats(self) -> dict:
        out = {"signals": self.signals.stats()}
        if self.can is not None:
            out["can"] = self.can.stats()
        return out

    def close(self) -> dict:
        if self.can is not None:
            self.can.close()
        self.signals.close()
        return self.stats()


class LoopRecording:
    """Records of one daemon run: see the module doc.

    ``role``: ``run``, ``control`` or ``plant``; ``name``: the folder's name after its
    time stamp (default: the role); ``link``:
    the link whose frames are logged (None: no CAN log); ``columns`` /
    ``dtypes``: the signal log's (runtime.node.recorder).
    """

    def __init__(self, cfg, base: str | Path, role: str, columns, dtypes, link=None, *, name: str | None = None,
                 info: dict | None = None, segments: bool = True, clock=time.monotonic):
        self.cfg = cfg
        self.base = Path(base)
        self.role = role
        self.name = name or role
        self.info = dict(info or {})  # what the record is of (controller, case), in every segment's "record"
        self.columns, self.dtypes = tuple(columns), tuple(dtypes)
        self.link = link
        self.clock = clock
        rc = cfg.record
        self.segments = segments
        self.interval_s = rc.segment_minutes * 60.0 if segments else 0.0
        self.retention_bytes = int(rc.retention_mb * 1e6) if rc.retention_mb else 0
        self.config = record_config(cfg)
        self.version = program_version()
        self.identity = process_identity()
        self.swept = self._sweep()  # before retention and before this run's own folders
        rec = RecordDir.create(self.base, self.name, config=self.config, version=self.version,
                               can_format=rc.can_format)
        copy_layout_files(cfg, rec.path)
        self.active = _Segment(cfg, rec.path, self.columns, self.dtypes, link, rc.can_format)
        self.active.rec = rec
        self.active_since = clock()
        self._note_segment(self.active, "start")
        self._put = self.active.signals.put
        if link is not None:
            self.active.can.attach(link)
        self.spare: _Segment | None = None
        self.retired: tuple[_Segment, str] | None = None
        self.rotate_requested = False
        self.arm_after = cfg.supervisor.arm_after_valid_cycles
        self.closed_segments = 0
        self.removed: list = []
        self.rows_dropped_before = 0  # dropped by segments already closed
        self.frames_dropped_before = 0
        self._last_dropped = (0, 0)
        self._ticks = 0
        self._errors_said: set[int] = set()
        self.segment_reasons: list[str] = ["start"]
        log.info("record: %s (signal log, %s)", rec.path,
                 f"CAN log {rec.can_log_path.name}" if link is not None else "no CAN log")
        self._retention()
        self._prepare_spare()  # set-up time: a re-arming in the first second finds it ready

    @property
    def path(self) -> Path:
        return self.active.rec.path

    # -- loop thread ----------------------------------------------------------------

    def put(self, row) -> bool:
        """One signal-log row. Real-time safe: never blocks, drops (and counts) when full."""
        return self._put(row)

    def before_cycle(self, sup=None) -> None:
        """Switch to the spare segment when one is due. Real-time safe (attribute assignments)."""
        if sup is not None and sup.armed:
            self.active.armed_seen = True  # (whether or not a spare is ready yet)
            sup = None
        seg = self.spare
        if seg is None:
            return
        if self.rotate_requested:
            self._switch(seg, "interval")
            return
        if sup is None or not self.segments:
            return
        if (self.active.armed_seen and sup.enable_requested and sup.state in (State.WAIT_SENSORS, State.READY)
              and sup.valid_cycles + 1 >= self.arm_after):
            # This cycle may arm: cut here, so the new segment holds the arming.
            self._switch(seg, "arming")

    def _switch(self, seg: _Segment, reason: str) -> None:
        old = self.active
        self.active = seg
        self._put = seg.signals.put
        if self.link is not None:
            seg.can.attach(self.link)
        self.spare = None
        self.rotate_requested = False
        self.retired = (old, reason)

    # -- housekeeping thread --------------------------------------------------------------

    def _sweep(self) -> list:
        """Staging folders of dead daemons under the base: recovered or removed, and said (see the module doc)."""
        try:
            swept = sweep_staging(self.base, self.identity)
        except OSError as exc:
            log.error("record: staging folders under %s not checked: %s", self.base, exc)
            return []
        for s in swept:
            if s.action == "recovered":
                log.warning("record: %s of a dead daemon (%s) held data: recovered as %s (marked recovered, "
                            "not closed)", s.path.name, s.why, s.record.name)
            elif s.action == "removed":
                log.info("record: removed %s, the empty staging folder of a dead daemon (%s)", s.path.name, s.why)
            elif "owner alive" in s.why:
                log.debug("record: %s: %s", s.path.name, s.why)
            else:
                log.warning("record: staging folder %s left alone: %s", s.path, s.why)
        return swept

    def _segment_meta(self, seg: _Segment | None = None) -> dict:
        """What a segment's ``record`` section says of it: role, columns, ``info``, its CAN log's time base."""
        meta = {"role": self.role, "columns": list(self.columns), **self.info}
        if seg is not None and seg.can is not None:
            meta["can_epoch_offset_ns"] = seg.can.epoch_offset_ns
        return meta

    def _staging_meta(self, seg: _Segment | None = None) -> dict:
        """What the spare segment's record will be, for a recovery after a kill (runtime.record.dirs)."""
        rec = self.active.rec
        return {"session": rec.session, "segment": rec.segment + 1, "name": rec.name, "previous": rec.path.name,
                "can_format": rec.can_format, "version": self.version, **self._segment_meta(seg)}

    def _staging(self) -> Path:
        """A staging folder with its owner file, the configuration (hidden name) and the layout files."""
        d = self.base / f"{STAGING_PREFIX}{self.active.rec.session}-{next(_staging_ids)}"
        d.mkdir(parents=True, exist_ok=False)
        write_staging_owner(d, self._staging_meta(), self.identity)  # first: the folder is never ownerless for long
        shutil.copyfile(self.active.rec.path / CONFIG_NAME, d / STAGED_CONFIG_NAME)
        copy_layout_files(self.cfg, d)
        return d

    def _prepare_spare(self) -> None:
        if self.spare is None and self.segments:
            d = self._staging()
            seg = _Segment(self.cfg, d, self.columns, self.dtypes, self.link, self.cfg.record.can_format)
            if seg.can is not None:  # the CAN log's time base, known once its writer is open
                write_staging_owner(d, self._staging_meta(seg), self.identity)
            self.spare = seg

    def _note_segment(self, seg: _Segment, reason: str) -> None:
        seg.rec.summary.write(record={"reason": reason, **self._segment_meta(seg)})

    def tick(self, summary_fn=None) -> None:
        """Housekeeping, once a second: name a switched-to segment, rotate on time, retention, journal."""
        self._ticks += 1
        if self.retired is not None:
            old, reason = self.retired
            self.retired = None
            self._finish_rotation(old, reason, summary_fn)
        if (self.interval_s and self.clock() - self.active_since >= self.interval_s and self.spare is not None
                and not self.rotate_requested):
            self.rotate_requested = True  # the loop switches before its next cycle
        try:
            self._prepare_spare()
        except OSError as exc:
            log.error("record: cannot open the next segment in %s: %s", self.base, exc)
        self._journal_overflow()
        self._journal_errors()
        if summary_fn is not None and self._ticks % 10 == 0:
            # A periodic summary, so a killed daemon leaves figures no older than 10 s.
            self.active.rec.summary.write(summary_fn())

    def _finish_rotation(self, old: _Segment, reason: str, summary_fn) -> None:
        stats = old.close()
        self.rows_dropped_before += stats["signals"]["dropped"]
        self.frames_dropped_before += stats.get("can", {}).get("dropped", 0)
        summary = summary_fn() if summary_fn is not None else {}
        summary = dict(summary, record_files=stats)
        new_rec = old.rec.rotate(reason, **summary)
        copy_layout_files(self.cfg, new_rec.path)
        self.active.move_into(new_rec)
        self.active_since = self.clock()
        self._note_segment(self.active, reason)
        self.closed_segments += 1
        self.segment_reasons.append(reason)
        log.info("record: new segment %s (%s); previous %s: %d rows", new_rec.path, reason, old.rec.path.name,
                 stats["signals"]["rows_written"])
        self._retention()

    def _retention(self) -> None:
        if not self.retention_bytes:
            return
        keep = [self.active.folder] + ([self.spare.folder] if self.spare is not None else [])
        for r in enforce_retention(self.base, self.retention_bytes, keep=keep):
            self.removed.append((str(r.path), r.bytes))
            log.warning("record: retention (%.0f MB under %s): removed %s, %.1f MB",
                        self.retention_bytes / 1e6, self.base, r.path.name, r.bytes / 1e6)

    def dropped(self) -> tuple[int, int]:
        seg = self.active
        rows = self.rows_dropped_before + seg.signals.dropped
        frames = self.frames_dropped_before + (seg.can.dropped if seg.can is not None else 0)
        return rows, frames

    def _journal_overflow(self) -> None:
        rows, frames = self.dropped()
        d_rows, d_frames = rows - self._last_dropped[0], frames - self._last_dropped[1]
        if d_rows or d_frames:
            log.warning("record: queue overflow, %d row(s) and %d CAN frame(s) not recorded in the last "
                        "second (%d and %d in all)", d_rows, d_frames, rows, frames)
        self._last_dropped = (rows, frames)

    def _journal_errors(self) -> None:
        """A writer thread that stopped (disk full, I/O error) is said once; its puts count as dropped."""
        for w in (self.active.signals, self.active.can):
            if w is not None and w.error is not None and id(w) not in self._errors_said:
                self._errors_said.add(id(w))
                log.error("record: %s writer stopped: %r; what follows is counted as not recorded", w.path.name,
                          w.error)

    def stats(self) -> dict:
        """For the daemon's summary (housekeeping or exit; allocates)."""
        rows, frames = self.dropped()
        seg = self.active
        return {"path": str(seg.folder), "base": str(self.base), "segments": self.closed_segments + 1,
                "segment_reasons": list(self.segment_reasons), "rows_put": seg.signals.rows_put,
                "rows_dropped": rows, "frames_dropped": frames,
                "frames_put": seg.can.stats()["frames_put"] if seg.can is not None else 0,
                "removed_by_retention": [p for p, _ in self.removed],
                "staging_recovered": [str(w.record) for w in self.swept if w.action == "recovered"],
                "staging_removed": [str(w.path) for w in self.swept if w.action == "removed"]}

    def close(self, summary: dict | None = None) -> Path:
        """At exit: finish the last segment (a switched-to one is named first), drop the spare."""
        if self.retired is not None:
            old, reason = self.retired
            self.retired = None
            self._finish_rotation(old, reason, None)
        if self.spare is not None:
            self.spare.close()
            shutil.rmtree(self.spare.folder, ignore_errors=True)
            self.spare = None
        self._journal_overflow()
        stats = self.active.close()
        self._journal_errors()
        rec = self.active.rec
        final = dict(summary or {})
        final["record_files"] = stats
        try:
            rec.close(**final)
        except OSError as exc:  # a full disk: the run's own summary is still printed; no traceback
            log.error("record: %s: summary.json not written at exit: %s; the record reads as killed", rec.path,
                      exc.strerror or exc)
        log.info("record: %s closed, %d rows, %s", rec.path, stats["signals"]["rows_written"],
                 f"{stats['can']['frames_written']} CAN frames" if "can" in stats else "no CAN log")
        return rec.path


def check_record_target(cfg, args) -> None:
    """Before the bus is opened: the records' base folder exists (or is made) and takes a file.

    A daemon refuses a bad ``--record`` / ``record.dir`` as it refuses any other
    bad setting, in one line with exit 2, without having touched the bus.
    """
    if getattr(args, "no_record", False) or not cfg.record.enabled:
        return
    import tempfile

    base = records_base(cfg, getattr(args, "record", None))
    try:
        if base.exists() and not base.is_dir():
            raise NotADirectoryError(20, "it is not a directory")
        base.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=base):
            pass
    except OSError as exc:
        raise ConfigError("record.dir", f"cannot write a record under {base}: {exc.strerror or exc}") from None


def open_recording(cfg, args, role: str, name: str, columns, dtypes, link=None, **info) -> LoopRecording | None:
    """The recording a daemon's ``--record`` / ``--no-record`` and ``record:`` ask for, or None.

    ``info`` (``controller=``, ``case=``) goes into every segment's summary from the start.
    """
    if getattr(args, "no_record", False) or not cfg.record.enabled:
        log.info("record: off")
        return None
    base = records_base(cfg, getattr(args, "record", None))
    try:
        return LoopRecording(cfg, base, role, columns, dtypes, link, name=name, info=info)
    except OSError as exc:
        # One line and exit 2, like any other set-up problem (--no-record runs without).
        raise ConfigError("record.dir", f"cannot write a record under {base}: {exc.strerror or exc}") from None


__all__ = ["LoopRecording", "check_record_target", "open_recording", "records_base", "under_systemd", "RECORD_DIR_ENV", "dir_size"]
