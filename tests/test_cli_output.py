"""Output that cannot be written ends a command with one line and exit 1, not a traceback."""
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def run_shell(redirect: str, args: str) -> subprocess.CompletedProcess:
    return subprocess.run(["bash", "-c", f"{sys.executable} -m runtime.cli {args} {redirect}"], cwd=ROOT,
                          capture_output=True, text=True, timeout=120,
                          env=dict(os.environ, PYTHONPATH=str(ROOT)))


@pytest.mark.skipif(not os.path.exists("/dev/full"), reason="no /dev/full on this system")
@pytest.mark.parametrize("args", ["check-config",
                                  "sim --controller pid --case 1 --duration-s 0.2 --json --quiet --no-report"])
def test_stdout_on_a_full_disk_is_one_line_and_exit_1(args):
    p = run_shell("> /dev/full", args)
    assert p.returncode == 1, p.stderr
    assert "Traceback" not in p.stderr
    assert "arcnn-hil: cannot write the output: No space left on device" in p.stderr
