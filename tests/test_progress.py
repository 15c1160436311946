"""The `sim` progress bar: what it draws, and that it stays off where it must."""
from __future__ import annotations

import io
import subprocess
import sys

from runtime.sim.progress import Progress, render

from conftest import ROOT


class Tty(io.StringIO):
    def isatty(self):
        return True


def test_the_line_says_runs_done_elapsed_and_remaining():
    assert render(0, 12, 3.0) == "[........................] 0/12 runs  0:03 elapsed, ? left"
    # 3 of 12 done in 30 s: 10 s a run, 9 to go.
    assert render(3, 12, 30.0) == "[######..................] 3/12 runs  0:30 elapsed, ~1:30 left"
    assert render(12, 12, 3725.0).endswith("1:02:05 elapsed, done")


def test_drawn_on_a_terminal_only():
    t = [0.0]
    tty = Tty()
    p = Progress(2, stream=tty, clock=lambda: t[0], interval_s=60)
    t[0] = 4.0
    p(1, 2)
    t[0] = 8.0
    p(2, 2)  # the last run ends the line
    out = tty.getvalue()
    assert out.startswith("\r[") and "1/2 runs  0:04 elapsed, ~0:04 left" in out
    assert out.rstrip(" \n").endswith("2/2 runs  0:08 elapsed, done") and out.endswith("\n")  # padded over the longer line
    pipe = io.StringIO()  # not a terminal: nothing at all
    q = Progress(2, stream=pipe)
    q(1, 2), q(2, 2), q.close()
    assert pipe.getvalue() == ""
    off = Tty()  # --quiet
    r = Progress(2, stream=off, enabled=False)
    r(2, 2)
    assert off.getvalue() == ""


def test_sim_draws_no_bar_into_a_pipe():
    proc = subprocess.run([sys.executable, "-m", "runtime.cli", "sim", "--controller", "pid", "--case", "1",
                           "--duration-s", "0.2", "--direct"], capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr
    assert "runs " not in proc.stderr and "\r" not in proc.stderr
