"""The conditioning delay's calibration excursion (CaseSpec.excursion, issue 14) and the
loop's open-loop rest voltage."""

from __future__ import annotations

import math

import pytest
from sma_plant.model import Actuator, Parameters
from sma_ekf.filter import StateEstimator

from sma_controller.experiments.loop import ClosedLoop, PulseTrain
from sma_controller.experiments.protocols_ekf import CaseSpec, excursion_voltage

P = Parameters.thesis()


def _spec(delay: float, excursion: float) -> CaseSpec:
    return CaseSpec("x", "p5", "square", 200.0, 15.0, 190.0, 10.0, delay, 60.0, 20.0, 1,
                    excursion=excursion)


def test_excursion_voltage_is_the_delays_last_seconds_at_v_sat():
    assert excursion_voltage(_spec(120.0, 0.0), 1.0) is None
    f = excursion_voltage(_spec(120.0, 25.0), 0.9)
    assert [f(t) for t in (0.0, 94.99, 95.0, 144.99, 119.995, 120.0)] == [
        0.0, 0.0, 0.9, 0.0, 0.9, 0.0]
    for bad in (-0.1, 120.5, math.inf, math.nan):
        with pytest.raises(ValueError, match="excursion"):
            excursion_voltage(_spec(120.0, bad), 1.0)


class _Never:
    def command(self, *a):
        raise AssertionError("the controller is called while the reference is idle")


class _Idle:
    delay = 1.0

    def active(self, t):
        return t >= self.delay - 1e-9

    def value(self, t):
        return 0.01

    def step_index(self, t):
        return int(self.active(t))


def test_rest_voltage_drives_the_plant_while_the_reference_is_idle():
    plant = Actuator(P, sigma=200.0, h=15.0, noise=False)
    est = StateEstimator(P, dt=P.t_s)
    loop = ClosedLoop(plant, est, _Never(), _Idle(),
                      rest_voltage=PulseTrain([(0.5, 1.0)], 0.7))
    vs = [loop.tick().voltage for _ in range(200)]
    assert vs[:100] == [0.0] * 100 and vs[100:] == [0.7] * 100
    with pytest.raises(AssertionError, match="idle"):
        loop.tick()  # t = 1 s: active, the controller's turn
