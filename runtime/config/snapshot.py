"""What a run record keeps of the configuration and the program: a self-contained snapshot.

:func:`record_config` is the validated configuration as plain data, with the
frame layout pointing at copies of its mapping and DBC files that
:func:`copy_layout_files` puts beside the record's ``config.yaml``: a record
decodes (report, replay, Vector tools) with the layout it was made with, even
after the project's DBC changes.  ``load_config(record/config.yaml)`` gives
the same configuration back (the copies resolve first, relative to the file).
"""
from __future__ import annotations

import functools
import shutil
import subprocess
from pathlib import Path

from runtime.config.schema import to_dict
from runtime.frames import layout_for

FRAMES_NAME = "frames.yaml"


def _layout_paths(cfg) -> tuple[Path, Path]:
    layout = layout_for(cfg)
    return Path(layout.frames_path), Path(layout.dbc_path)


def record_config(cfg) -> dict:
    """``cfg`` as plain data for ``config.yaml``: no ``source_path``, layout files by their copies' names."""
    data = to_dict(cfg)
    data.pop("source_path", None)
    _, dbc = _layout_paths(cfg)
    data["layout"] = dict(data["layout"], frames_path=FRAMES_NAME, dbc_path=dbc.name)
    return data


def copy_layout_files(cfg, dest: str | Path) -> list[Path]:
    """Copy the frame mapping and the DBC ``cfg`` uses into ``dest``; returns the copies."""
    frames, dbc = _layout_paths(cfg)
    dest = Path(dest)
    out = [dest / FRAMES_NAME, dest / dbc.name]
    shutil.copyfile(frames, out[0])
    shutil.copyfile(dbc, out[1])
    return out


@functools.lru_cache(maxsize=1)
def program_version() -> str:
    """``arcnn-hil`` package version, and the git commit when running from a checkout."""
    try:
        from importlib.metadata import version

        v = version("arcnn-hil")
    except Exception:  # noqa: BLE001 - not installed: still a record
        v = "unknown"
    root = Path(__file__).resolve().parent.parent.parent
    if (root / ".git").exists():
        try:
            rev = subprocess.run(["git", "-C", str(root), "describe", "--always", "--dirty", "--abbrev=10"],
                                 capture_output=True, text=True, timeout=5)
            if rev.returncode == 0 and rev.stdout.strip():
                v += "+g" + rev.stdout.strip()
        except (OSError, subprocess.SubprocessError):
            pass
    return v
