"""ekf_node in-process: lockstep equals the filter called directly, zone(k-1) sync,
rejected samples, coasting on missing strain, parameter validation."""

from __future__ import annotations

import math
import struct

import pytest

rclpy = pytest.importorskip("rclpy")
pytest.importorskip("sma_msgs.msg")

from rclpy.parameter import Parameter  # noqa: E402
from sma_msgs.msg import ControlZone, EstimatedState, StrainMeasurement  # noqa: E402

from sma_ekf.filter.adaptive import ADAPTABLE, AdaptiveEstimate  # noqa: E402
from sma_ekf.nodes.ekf_node import CORRECTIONS, EkfNode  # noqa: E402
from sma_ekf.filter import StateEstimator  # noqa: E402
from sma_plant.model import Actuator  # noqa: E402
from sma_plant.ros import testing  # noqa: E402
from sma_plant.ros.node_util import ParameterError  # noqa: E402
from sma_plant.ros.testing import Harness  # noqa: E402


ctx = testing.ctx  # the rclpy Context fixture


#: EstimatedState field -> AdaptiveEstimate field (written out: not ekf_node's table)
CORRECTION_FIELDS = {"eps_l_correction": "eps_L_correction",
                     "rho_correction": "rho_correction", "dt_correction": "dT_correction",
                     "dt_a_correction": "dT_A_correction",
                     "dt_m_correction": "dT_M_correction",
                     "t_inf_correction": "T_inf_correction",
                     "c2_correction": "c2_correction", "p_in_correction": "P_in_correction"}


def _corrections(m: EstimatedState) -> list[float]:
    """Every parameter correction of an estimate and its standard deviation."""
    return [getattr(m, f + sfx) for f in CORRECTION_FIELDS for sfx in ("", "_std")]


def _same_corrections(m: EstimatedState, e) -> bool:
    """The message's corrections and stds are the estimate's, bitwise (NaN = NaN)."""
    n = 2 * len(CORRECTION_FIELDS)
    ours = struct.pack(f"<{n}d", *_corrections(m))
    theirs = struct.pack(f"<{n}d", *(float(getattr(e, name + sfx))
                                   for name in CORRECTION_FIELDS.values()
                                   for sfx in ("", "_std")))
    return ours == theirs


def _voltage(k: int) -> float:
    return 1.0 if 40 <= k < 400 else 0.0


def _zone(k: int) -> int:
    return 1 if 300 <= k < 350 else 0  # an arbitrary zone sequence to exercise the sync


def test_lockstep_equals_the_filter_and_waits_for_zone(ctx):
    node = EkfNode(context=ctx, parameter_overrides=[
        Parameter("clock", value="lockstep"), Parameter("sigma0", value=205.0),
        Parameter("use_zone", value=True)])
    h = Harness(ctx, node)
    out: list[EstimatedState] = h.recorder(EstimatedState, "estimate")
    pub_s = h.publisher(StrainMeasurement, "strain")
    pub_z = h.publisher(ControlZone, "zone")
    assert h.spin_until(lambda: pub_s.get_subscription_count() > 0
                        and h.peer.count_publishers("estimate") > 0, 5.0)
    plant = Actuator(noise_seed=3)
    samples = [plant.state]
    for k in range(420):
        samples.append(plant.step(_voltage(k)))
    n = 420
    for k in range(n):
        s = samples[k]
        m = StrainMeasurement(tick=k, strain=s.strain_measured,
                              voltage_applied=_voltage(k - 1) if k else 0.0)
        pub_s.publish(m)
        if k > 0:
            # strain(k) must not be processed before zone(k-1): send that zone late
            if k % 50 == 1:
                assert h.spin_until(lambda: False, 0.003) is False
                assert len(out) == k, "strain(k) processed before zone(k-1) arrived"
            pub_z.publish(ControlZone(tick=k - 1, zone=0, transformation_zone=_zone(k - 1)))
        assert h.spin_until(lambda k=k: len(out) == k + 1, 5.0), f"tick {k}"
    ref = StateEstimator(sigma0=205.0)
    for k in range(n):
        e = ref.step(_voltage(k - 1) if k else 0.0, samples[k].strain_measured,
                     _zone(k - 1) if k else 0)
        m = out[k]
        assert m.tick == k
        assert (m.t1, m.sigma, m.h, m.strain) == (e.T1, e.sigma, e.h, e.strain)  # bitwise
        assert list(m.covariance) == [float(c) for c in e.covariance.ravel()]
        assert all(math.isnan(v) for v in _corrections(m))  # adapt: none by default
    # a duplicate strain(k) (plant re-send) is answered with the same estimate
    pub_s.publish(StrainMeasurement(tick=n - 1, strain=samples[n - 1].strain_measured,
                                    voltage_applied=0.0))
    assert h.spin_until(lambda: len(out) == n + 1, 5.0)
    assert out[-1].tick == n - 1 and out[-1].sigma == out[n - 1].sigma
    h.close()


def test_lockstep_default_uses_the_estimators_own_zone(ctx):
    node = EkfNode(context=ctx, parameter_overrides=[Parameter("clock", value="lockstep")])
    h = Harness(ctx, node)
    out: list[EstimatedState] = h.recorder(EstimatedState, "estimate")
    pub_s = h.publisher(StrainMeasurement, "strain")
    assert h.spin_until(lambda: pub_s.get_subscription_count() > 0
                        and h.peer.count_publishers("estimate") > 0, 5.0)
    plant = Actuator(noise_seed=4)
    ref = StateEstimator()
    for k in range(60):
        v_prev = _voltage(k - 1) if k else 0.0
        pub_s.publish(StrainMeasurement(tick=k, strain=plant.state.strain_measured,
                                        voltage_applied=v_prev))
        e = ref.step(v_prev, plant.state.strain_measured, None)
        assert h.spin_until(lambda k=k: len(out) == k + 1, 5.0), "no zone is awaited"
        assert (out[-1].t1, out[-1].sigma) == (e.T1, e.sigma)
        plant.step(_voltage(k))
    h.close()


def test_realtime_rejects_bad_samples_and_coasts(ctx):
    node = EkfNode(context=ctx, parameter_overrides=[Parameter("strain_timeout", value=0.05)])
    h = Harness(ctx, node)
    out: list[EstimatedState] = h.recorder(EstimatedState, "estimate")
    pub_s = h.publisher(StrainMeasurement, "strain")
    assert h.spin_until(lambda: pub_s.get_subscription_count() > 0, 5.0)
    plant = Actuator(noise_seed=5)
    for k in range(20):
        pub_s.publish(StrainMeasurement(tick=k, strain=plant.state.strain_measured))
        plant.step(0.0)
        h.ex.spin_once(timeout_sec=0.005)
    assert h.spin_until(lambda: len(out) >= 20, 5.0)
    sigma_before = out[-1].sigma
    for bad in (math.nan, math.inf, 0.9):
        pub_s.publish(StrainMeasurement(tick=20, strain=bad))
    h.spin_until(lambda: False, 0.02)
    assert node.diag.counters["rejected_strain"] == 3
    assert all(math.isfinite(m.sigma) for m in out)
    # no strain: coasting with stale estimates, one per missed tick
    n_fresh = len(out)
    assert h.spin_until(lambda: len(out) > n_fresh + 10, 3.0)
    assert all(m.stale for m in out[n_fresh:])
    assert math.isnan(out[-1].nis)
    assert node.stale
    ticks = [m.tick for m in out[n_fresh:]]
    assert ticks == list(range(ticks[0], ticks[0] + len(ticks)))
    # samples return: fresh estimates again, tick continues from the plant's tick
    k = out[-1].tick + 1
    pub_s.publish(StrainMeasurement(tick=k, strain=plant.state.strain_measured))
    assert h.spin_until(lambda: not out[-1].stale, 3.0)
    assert not node.stale and out[-1].tick == k
    assert abs(out[-1].sigma - sigma_before) < 5.0
    h.close()


def test_invalid_parameters(ctx):
    with pytest.raises(ParameterError, match="q"):
        EkfNode(context=ctx, parameter_overrides=[Parameter("q", value=[1.0, 2.0])])
    with pytest.raises(ParameterError, match="h0"):
        EkfNode(context=ctx, parameter_overrides=[Parameter("h0", value=-3.0)])
    with pytest.raises(ParameterError, match="A_S"):
        EkfNode(context=ctx, parameter_overrides=[Parameter("model.A_S", value=99.0)])
    with pytest.raises(ParameterError, match="not both"):
        EkfNode(context=ctx, parameter_overrides=[Parameter("adapt", value=["dT", "dT_A"])])
    with pytest.raises(ParameterError, match="names among"):
        EkfNode(context=ctx, parameter_overrides=[Parameter("adapt", value=["dT_X"])])
    node = EkfNode(context=ctx)
    res = node.set_parameters([Parameter("strain_timeout", value=-1.0)])[0]
    assert not res.successful
    assert node.params["strain_timeout"] == 0.05
    res = node.set_parameters([Parameter("sigma0", value=100.0)])[0]
    assert not res.successful and "read-only" in res.reason
    node.destroy_node()


def test_memory_rule_parameter(ctx):
    """model.memory (MODEL.md 6, 8): the estimator's rule, the plant's parameter name."""
    with pytest.raises(ParameterError, match="return_point, zone_entry"):
        EkfNode(context=ctx, parameter_overrides=[Parameter("model.memory", value="x")])
    node = EkfNode(context=ctx)
    assert node.estimator.memory_rule == "return_point"
    node.destroy_node()
    node = EkfNode(context=ctx, parameter_overrides=[Parameter("model.memory",
                                                               value="zone_entry")])
    assert node.estimator.memory_rule == "zone_entry"
    node.destroy_node()


def test_lockstep_fuses_resistance_adapts_and_warns_on_mismatch(ctx):
    """Issue 14: samples with a resistance are fused (the same numbers as
    AdaptiveEstimator called directly), the correction is published, and a strain noise
    4x the model's raises a mismatch WARN on /diagnostics."""
    from sma_ekf.filter.adaptive import AdaptiveEstimator
    from sma_plant.model.self_sensing import ResistanceSensor

    node = EkfNode(context=ctx, parameter_overrides=[
        Parameter("clock", value="lockstep"), Parameter("adapt", value=["eps_L", "dT"]),
        Parameter("mismatch_window", value=50), Parameter("mismatch_hold", value=0.5)])
    h = Harness(ctx, node)
    out: list[EstimatedState] = h.recorder(EstimatedState, "estimate")
    pub_s = h.publisher(StrainMeasurement, "strain")
    assert h.spin_until(lambda: pub_s.get_subscription_count() > 0
                        and h.peer.count_publishers("estimate") > 0, 5.0)
    plant = Actuator(noise_seed=3, noise_variance=2e-7)  # 4x the estimator's noise
    sensor = ResistanceSensor(seed=4)
    ref = AdaptiveEstimator(adapt=("eps_L", "dT"), nis_window=50, nis_hold=100)
    for _k, m, e in _lockstep_with_resistance(h, pub_s, out, plant, sensor, ref, 420,
                                              _voltage):
        assert (m.sigma, m.h, m.t1) == (e.sigma, e.h, e.T1)  # bitwise
        assert (math.isnan(m.nis_resistance) and math.isnan(e.nis_resistance)) or (
            m.nis_resistance == e.nis_resistance)
        assert m.eps_l_correction == e.eps_L_correction and math.isnan(m.rho_correction)
        assert m.dt_correction == e.dT_correction and math.isnan(m.dt_a_correction)
        assert _same_corrections(m, e)
    assert sum(math.isfinite(m.nis_resistance) for m in out) > 300
    assert out[-1].mismatch & 1
    assert node.diag.level == 1 and "mismatch" in node.diag._message
    h.close()


def _lockstep_with_resistance(h, pub_s, out, plant, sensor, ref, n, voltage):
    """Publish ``n`` plant samples with a resistance sample each (the voltage profile
    ``voltage(k)``, applied one tick late as the plant does), wait for each estimate and
    yield (k, the node's EstimatedState, ``ref``'s estimate of the same sample); the
    plant steps after the caller has checked the tick."""
    for k in range(n):
        s = plant.state
        v = voltage(k - 1) if k else 0.0
        r, var = sensor.measure(v, s.r_el)
        pub_s.publish(StrainMeasurement(tick=k, strain=s.strain_measured, voltage_applied=v,
                                        resistance=r, resistance_variance=var))
        assert h.spin_until(lambda k=k: len(out) == k + 1, 5.0), f"tick {k}"
        yield k, out[k], ref.step(v, s.strain_measured, resistance=r, resistance_variance=var)
        plant.step(voltage(k))


def test_every_correction_has_its_message_fields():
    """ekf_node's table: each adaptable correction once, in ADAPTABLE order, with its
    EstimatedState fields (value, std) and its AdaptiveEstimate fields."""
    assert tuple(a for a, _f, _u in CORRECTIONS) == ADAPTABLE
    assert {f: f"{a}_correction" for a, f, _u in CORRECTIONS} == CORRECTION_FIELDS
    msg = EstimatedState.get_fields_and_field_types()
    est = AdaptiveEstimate.__dataclass_fields__
    for f, name in CORRECTION_FIELDS.items():
        assert msg[f] == msg[f + "_std"] == "double"
        assert name in est and name + "_std" in est


def _heat_then_cool(k: int) -> float:
    """1 V through the austenite window (dT_A, T_inf move), then 0 V through zone b
    (dT_M moves): the profile of P3's pulses, shortened."""
    return 1.0 if 40 <= k < 1800 else 0.0


@pytest.mark.timeout(240)
def test_lockstep_publishes_the_law_and_ambient_offsets(ctx):
    """Issue 14: with adapt rho, dT_A, dT_M, T_inf, c2, P_in every correction and its std is
    published, bitwise AdaptiveEstimator's; eps_L and dT (not estimated) are NaN; each
    estimated one is learnt where observable (moves from 0, std below its prior) and
    /diagnostics carries the same numbers."""
    from sma_plant.model.self_sensing import ResistanceSensor

    from sma_ekf.filter.adaptive import DEFAULT_P0_ADAPT, AdaptiveEstimator

    adapt = ("rho", "dT_A", "dT_M", "T_inf", "c2", "P_in")
    node = EkfNode(context=ctx, parameter_overrides=[
        Parameter("clock", value="lockstep"), Parameter("adapt", value=list(adapt))])
    h = Harness(ctx, node)
    out: list[EstimatedState] = h.recorder(EstimatedState, "estimate")
    pub_s = h.publisher(StrainMeasurement, "strain")
    assert h.spin_until(lambda: pub_s.get_subscription_count() > 0
                        and h.peer.count_publishers("estimate") > 0, 5.0)
    plant = Actuator(noise_seed=6)
    sensor = ResistanceSensor(seed=7)
    ref = AdaptiveEstimator(adapt=adapt)
    for k, m, e in _lockstep_with_resistance(h, pub_s, out, plant, sensor, ref, 2100,
                                             _heat_then_cool):
        assert (m.tick, m.sigma, m.h, m.t1) == (k, e.sigma, e.h, e.T1)  # bitwise
        assert _same_corrections(m, e), f"tick {k}"
        assert math.isnan(m.eps_l_correction) and math.isnan(m.eps_l_correction_std)
        assert math.isnan(m.dt_correction) and math.isnan(m.dt_correction_std)
    last = out[-1]
    for a, f in (("rho", "rho_correction"), ("dT_A", "dt_a_correction"),
                 ("dT_M", "dt_m_correction"), ("T_inf", "t_inf_correction"),
                 ("c2", "c2_correction"), ("P_in", "p_in_correction")):
        assert any(getattr(m, f) != 0.0 for m in out), f"{a} never moved"
        assert 0.0 < getattr(last, f + "_std") < math.sqrt(DEFAULT_P0_ADAPT[a]), a
    diag = node._diag_values()
    assert diag["dT_A correction [degC]"] == last.dt_a_correction
    assert diag["dT_M correction std [degC]"] == last.dt_m_correction_std
    assert diag["T_inf correction std [degC]"] == last.t_inf_correction_std
    assert diag["c2 correction [1]"] == last.c2_correction
    assert diag["P_in correction std [1]"] == last.p_in_correction_std
    assert math.isnan(diag["eps_L correction [strain]"])
    h.close()
