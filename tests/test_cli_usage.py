"""Usage errors of every subcommand are one line on stderr with exit 2, never argparse's two."""
import pytest

from runtime.cli import main


@pytest.mark.parametrize("argv", [["sim", "--set"], ["bogus"], ["sim", "--jobs", "x"], ["control", "--controller", "lqr"],
                                  ["check-config", "--nope"], ["latency-test", "--rate-hz"], []])
def test_usage_error_is_one_line_exit_2(argv, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "error:" in err[0], err


def test_help_still_prints_usage(capsys):
    assert main(["--help"]) == 0
    assert "usage:" in capsys.readouterr().out


@pytest.mark.parametrize("argv, option", [
    (["status", "--duration-s", "0.2", "--window-s", "nan"], "--window-s"),   # was a ValueError traceback
    (["status", "--duration-s", "0.2", "--window-s", "inf"], "--window-s"),   # was an OverflowError traceback
    (["status", "--duration-s", "0.2", "--window-s", "1e300"], "--window-s"),
    (["status", "--duration-s", "0.2", "--window-s", "0"], "--window-s"),     # was a view without a window
    (["status", "--duration-s", "0.2", "--window-s", "-1"], "--window-s"),
    (["status", "--duration-s", "1e300"], "--duration-s"),                    # was an OverflowError traceback
    (["run", "--no-record", "--duration-s", "1e306"], "--duration-s"),       # was an OverflowError traceback
])
def test_a_bad_daemon_option_is_one_line_with_its_range_exit_2(argv, option, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"error: {option}:" in err[0] and "allowed" in err[0], err


@pytest.mark.parametrize("argv", [["run", "--no-record", "--duration-s", "1e12", "--bogus"],
                                  ["status", "--window-s", "x"], ["plant", "--case", "0"], ["plant", "--case", "-1"]])
def test_daemon_usage_errors_are_one_line(argv, capsys):
    assert main(argv) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1


@pytest.mark.parametrize("argv", [["check-config", "--config", "/" + "a" * 100_000],
                                  ["run", "--controller", "x" * 100_000],
                                  ["check-config", "--set", "a" * 100_000 + "=1"]])
def test_a_huge_argument_is_not_echoed_whole(argv, capsys):
    # Before: the whole 100 000 characters on the one error line.
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and len(err[0]) < 1000, len(err[0])


@pytest.mark.parametrize("command", ["control", "plant"])
def test_a_record_folder_that_cannot_be_written_is_refused_before_the_bus(command, tmp_path):
    """`--record` naming a file is exit 2 in one line before any bus is opened: with a SocketCAN bus
    (absent here, or down on a rig) it used to open the bus first and exit 3 on the bus error."""
    import subprocess
    import sys

    p = subprocess.run([sys.executable, "-m", "runtime.cli", command, "--record", "/dev/null",
                        "--set", "bus.interface=socketcan", "--set", "bus.channel=vcan0", "--duration-s", "0.1"],
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 2, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "record.dir" in lines[0] and "/dev/null" in lines[0] and "not a directory" in lines[0], lines
    assert "socketcan" not in p.stderr and "CAN interface" not in p.stderr
