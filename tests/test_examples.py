"""The example sweep specs the README and docs point at are valid: every run's configuration builds."""
from pathlib import Path

import pytest

from runtime.sim.sweep import plan, read_spec

EXAMPLES = sorted((Path(__file__).resolve().parent.parent / "examples").glob("sweep*.yaml"))


def test_there_are_examples():
    assert {p.name for p in EXAMPLES} >= {"sweep.yaml", "sweep-gains.yaml"}


@pytest.mark.parametrize("path", EXAMPLES, ids=lambda p: p.name)
def test_an_example_spec_plans_every_run(path):
    spec = read_spec(path)
    samples, jobs = plan(spec)
    assert len(jobs) == len(samples) * len(spec.controllers) * len(spec.cases) > 0
