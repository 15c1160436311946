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
