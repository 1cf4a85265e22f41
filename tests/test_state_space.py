"""The exported state-space model against the banded frequency response."""

import numpy as np
import pytest

from moldosc.beam import FdBeam


@pytest.mark.parametrize("scheme", ["fd", "fd-collocated"])
def test_state_space_reproduces_the_frequency_response(testbed, scheme):
    beam = FdBeam(testbed.beam, 20, scheme)
    a, b, c, d = beam.state_space().dense()
    for f in [1.0, 9.0, 40.0]:
        s = 2j * np.pi * f
        y = c @ np.linalg.solve(s * np.eye(a.shape[0]) - a, b[:, 0]) + d[:, 0]
        h, force = beam.response(np.array([s]))
        assert y[0] == pytest.approx(h[0], rel=1e-8)
        assert y[1] == pytest.approx(s * h[0], rel=1e-8)
        assert y[2] == pytest.approx(force[0], rel=1e-7)


def test_gravity_input_gives_the_static_sag(testbed):
    beam = FdBeam(testbed.beam, 30, "fd")
    a, b, c, d = beam.state_space().dense()
    x = np.linalg.solve(a, -b[:, 1] * testbed.beam.gravity)
    sag = beam.static_sag()
    assert (c @ x)[0] == pytest.approx(sag.mold_m, rel=1e-9)
    assert (c @ x)[2] == pytest.approx(sag.piston_force_n, rel=1e-9)


def test_python_control_state_space(testbed):
    control = pytest.importorskip("control")
    sys = FdBeam(testbed.beam, 10, "fd").state_space().to_control()
    assert isinstance(sys, control.StateSpace)
    assert sys.ninputs == 2 and sys.noutputs == 3
    dc = sys(0.01j * 2 * np.pi)[0, 0]
    assert dc == pytest.approx(-1.0, abs=1e-3)
