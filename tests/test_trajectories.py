import math

import pytest

from runtime.control.trajectories import PaperSine, PointToPoint, Reference, SumOfSines


def numeric_derivatives(f, t, h=1e-4):
    x = lambda tt: f(tt)[0]
    d1 = (x(t + h) - x(t - h)) / (2 * h)
    v = lambda tt: f(tt)[1]
    d2 = (v(t + h) - v(t - h)) / (2 * h)
    a = lambda tt: f(tt)[2]
    d3 = (a(t + h) - a(t - h)) / (2 * h)
    return d1, d2, d3


TRAJECTORIES = {
    "paper": PaperSine(1.0, 1.0, 0.01),
    "paper_fast": PaperSine(0.3, 2.0 * math.pi * 0.5, 0.5),
    "sines": SumOfSines((0.5, 0.2), (1.2, 4.4), (0.0, 0.7), 0.01),
    "point_to_point": PointToPoint(0.5, 2.0, 1.0),
}


@pytest.mark.parametrize("name", sorted(TRAJECTORIES))
@pytest.mark.parametrize("t", [0.3, 1.7, 2.5, 3.9, 7.3, 12.1, 19.9])
def test_analytic_derivatives_match_numerical(name, t):
    traj = TRAJECTORIES[name]
    x, v, a, j = traj.eval(t)
    nv, na, nj = numeric_derivatives(traj.eval, t)
    scale = 1.0 + abs(v) + abs(a) + abs(j)
    assert v == pytest.approx(nv, abs=1e-6 * scale)
    assert a == pytest.approx(na, abs=1e-6 * scale)
    assert j == pytest.approx(nj, abs=1e-5 * scale)


def test_paper_trajectory_is_the_papers_x1d():
    traj = PaperSine()
    for t in (0.5, 4.0, 15.0):
        assert traj.eval(t)[0] == pytest.approx(math.sin(t) * (1 - math.exp(-0.01 * t ** 3)), rel=1e-12)


def test_point_to_point_is_c3_at_move_boundaries():
    traj = PointToPoint(0.5, 2.0, 1.0)
    for tb in (1.0, 3.0, 4.0, 6.0):  # dwell→move, move→dwell, dwell→move back, back→dwell
        before, after = traj.eval(tb - 1e-9), traj.eval(tb + 1e-9)
        for k in range(4):
            assert before[k] == pytest.approx(after[k], abs=1e-6)
    assert traj.eval(3.5)[0] == pytest.approx(0.5)


def test_reference_places_trajectory_at_origin_and_offset():
    ref = Reference(PaperSine(), origin_s=2.0, offset_m=0.1)
    assert ref.eval(2.0) == (pytest.approx(0.1), 0.0, 0.0, 0.0)
    assert ref.eval(5.0)[0] == pytest.approx(0.1 + PaperSine().eval(3.0)[0])
