"""report.replay_estimator: the ekf_node's estimator replayed on recorded samples, the
resistance channel (self-sensing) included (no processes: a Run built in memory)."""

from pathlib import Path
from types import SimpleNamespace

import numpy as np
from sma_controller.graph import report
from sma_ekf.nodes.ekf_node import EKF_SPECS, EkfNode
from sma_plant.model import Actuator, Parameters
from sma_plant.model.self_sensing import ResistanceSensor


def _recorded_run(n=600, with_resistance=True):
    """A lockstep-like recording: plant samples (strain, applied voltage, resistance) and
    the estimates the node's estimator made from them."""
    p = Parameters.thesis()
    plant = Actuator(p, sigma=200.0, h=15.0, noise=True, noise_seed=3)
    sensor = ResistanceSensor(seed=4, enabled=with_resistance)
    est = EkfNode._make_estimator(report._defaults(EKF_SPECS))
    strain, estimate = {}, {}
    for k in range(n):
        V = 1.0 if 100 <= k < 400 else 0.0
        y = float(plant.state.strain_measured)
        r, var = sensor.measure(V, float(plant.state.r_el))
        strain[k] = SimpleNamespace(strain=y, voltage_applied=V, resistance=r,
                                    resistance_variance=var)
        e = est.step(V, y, None, resistance=r, resistance_variance=var)
        estimate[k] = SimpleNamespace(
            t1=e.T1, t2=e.T2, xi_s=e.xi_s, xi_t=e.xi_t, xi=e.xi, strain=e.strain,
            r_el=e.r_el, sigma=e.sigma, h=e.h, innovation=e.innovation, nis=e.nis,
            estimator_zone=int(e.zone), covariance=e.covariance.ravel().copy())
        plant.step(V)
    return report.Run(path=Path("mem"), namespace="/sma",
                      messages={"strain": strain, "estimate": estimate}, counts={},
                      duplicates={}, diagnostics=[], scenario={},
                      run={"nodes": {"estimator": {}}})


def test_replay_fuses_the_recorded_resistance_samples():
    run = _recorded_run()
    ticks = list(range(600))
    out = report.replay_estimator(run, ticks, [None] * 600)
    assert out is not None and len(out) == 600
    # the resistance moved the estimate: without it the replay would not match
    assert np.isfinite([e.nis_resistance for e in out[150:400]]).all()
    for sm in run.messages["strain"].values():
        sm.resistance = sm.resistance_variance = float("nan")
    assert report.replay_estimator(run, ticks, [None] * 600) is None


def test_replay_without_resistance_samples():
    run = _recorded_run(n=300, with_resistance=False)
    out = report.replay_estimator(run, list(range(300)), [None] * 300)
    assert out is not None
    assert all(np.isnan(e.nis_resistance) for e in out)
