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
