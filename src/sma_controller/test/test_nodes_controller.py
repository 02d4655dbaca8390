"""reference_node, zone_selector_node and controller_node in-process (own Context, one
executor): outputs against the cores called directly (bitwise), parameters at start and at
run time, input rejection, lockstep duplicates, and a small lockstep closed loop against
the offline runner (sma_controller.experiments.loop)."""

from __future__ import annotations

import math
from pathlib import Path
from types import SimpleNamespace

import pytest

rclpy = pytest.importorskip("rclpy")
pytest.importorskip("sma_msgs.msg")

import yaml  # noqa: E402
from sma_msgs.msg import ControllerStatus, EstimatedState, StrainMeasurement  # noqa: E402
from sma_msgs.msg import ControlZone as ControlZoneMsg  # noqa: E402
from sma_msgs.msg import StrainReference, VoltageCommand  # noqa: E402

from sma_controller.nodes import controller_node, reference_node, zone_selector_node  # noqa: E402
from sma_controller.nodes.controller_node import ControllerNode  # noqa: E402
from sma_controller.nodes.inputs import TickInputs  # noqa: E402
from sma_controller.control.pid import (  # noqa: E402
    FixedPid,
    SwitchedController,
    VariablePid,
    VariablePidGains,
    VariablePidOptions,
)
from sma_controller.control.reference import CsvReference, RandomSteps, Square  # noqa: E402
from sma_controller.nodes.reference_node import ReferenceNode  # noqa: E402
from sma_controller.nodes.zone_selector_node import ZoneSelectorNode  # noqa: E402
from sma_controller.control.zones import ControlZone, ZoneSelector, strain_error  # noqa: E402
from sma_plant.model import Parameters  # noqa: E402
from sma_plant.ros import testing  # noqa: E402
from sma_plant.ros.node_util import ParameterError, TickSync  # noqa: E402
from sma_plant.ros.testing import Harness, params  # noqa: E402

P = Parameters.thesis()
DT = 0.005
Z = ControlZone
CONFIG = Path(__file__).resolve().parents[1] / "config"
pytestmark = pytest.mark.timeout(60)
ctx = testing.ctx  # the rclpy Context fixture


def _stamp(msg, k):
    ns = int(round(k * DT * 1e9))
    msg.header.stamp.sec = ns // 1_000_000_000
    msg.header.stamp.nanosec = ns % 1_000_000_000
    msg.header.frame_id = "sma_wire"
    return msg


def strain_msg(k, y):
    m = _stamp(StrainMeasurement(), k)
    m.tick, m.strain, m.voltage_applied = k, y, 0.0
    m.current = m.resistance = math.nan
    return m


def estimate_msg(k, e, zone=0, stale=False):
    """EstimatedState from an object with the sma_ekf.filter.Estimate attribute names."""
    m = _stamp(EstimatedState(), k)
    m.tick = k
    m.t1, m.t2, m.xi_s, m.xi_t, m.xi = e.T1, e.T2, e.xi_s, e.xi_t, e.xi
    m.strain, m.r_el, m.sigma, m.h = e.strain, e.r_el, e.sigma, e.h
    m.estimator_zone = zone
    m.stale = stale
    return m


def reference_msg(k, value, index, active=True):
    m = _stamp(StrainReference(), k)
    m.tick, m.strain, m.step_index, m.active = k, value, index, active
    return m


def zone_msg(k, zone, tz=0):
    m = _stamp(ControlZoneMsg(), k)
    m.tick, m.zone, m.transformation_zone = k, zone, tz
    return m


def _stamp_ns(msg):
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


# ---- configuration ----------------------------------------------------------------------
@pytest.mark.parametrize("module, yaml_name", [
    (reference_node, "reference.yaml"), (zone_selector_node, "zone_selector.yaml"),
    (controller_node, "controller.yaml")])
def test_yaml_defaults_equal_the_declared_defaults(module, yaml_name):
    specs = {"reference.yaml": "REFERENCE_SPECS", "zone_selector.yaml": "ZONE_SPECS",
             "controller.yaml": "CONTROLLER_SPECS"}[yaml_name]
    specs = {s.name: s for s in getattr(module, specs)}
    doc = yaml.safe_load((CONFIG / yaml_name).read_text())["/**"]["ros__parameters"]

    def flat(d, prefix=""):
        for k, v in d.items():
            if isinstance(v, dict):
                yield from flat(v, prefix + k + ".")
            else:
                yield prefix + k, v
    given = dict(flat(doc))
    for name, value in given.items():
        assert name in specs, f"{yaml_name}: {name} is not a parameter"
        assert value == specs[name].default and type(value) is type(specs[name].default), name
    missing = [n for n in specs if n not in given and not n.startswith("model.")]
    assert not missing, f"{yaml_name} lacks {missing}"


def test_tick_inputs_duplicates_restart_late_and_gaps():
    fired, dups, restarts = [], [], []
    sync = TickSync(("a", "strain"), lambda k, m: fired.append(k))
    ti = TickInputs(sync, 0.005, dups.append, restarts.append)
    m = SimpleNamespace
    for k in (0, 1):
        ti.receive("a", m(tick=k))
        ti.receive("strain", m(tick=k))
    assert fired == [0, 1]
    ti.receive("strain", m(tick=1))
    assert dups == [1] and ti.duplicates == 1
    ti.receive("a", m(tick=0))
    assert ti.late == 1 and restarts == []
    ti.receive("strain", m(tick=0))  # the tick count starts again: a new run
    assert restarts == [0] and sync.last_fired == -1
    ti.receive("a", m(tick=0))
    assert fired == [0, 1, 0]
    assert [ti.dt_for(k) for k in (0, 1, 2, 5, 6)] == [None, None, None, 3 * 0.005, None]


# ---- reference_node ---------------------------------------------------------------------
def test_reference_node_follows_the_generator_and_rebuilds(ctx, tmp_path):
    node = ReferenceNode(context=ctx, parameter_overrides=params(
        kind="square", period=1.0, time_high=0.4, low=0.01, high=0.03, delay=0.25))
    h = Harness(ctx, node)
    pub = h.publisher(StrainMeasurement, "strain")
    got = h.recorder(StrainReference, "reference")
    try:
        h.wait_connected()
        gen = Square(period=1.0, time_high=0.4, low=0.01, high=0.03, delay=0.25)

        def feed(ticks):
            start = len(got)
            for i, k in enumerate(ticks):
                pub.publish(strain_msg(k, 0.05))
                assert h.wait_len(got, start + i + 1), f"no reference for {k}"
            return got[start:]

        out = feed(range(0, 300))
        for m in out:
            t = m.tick * DT
            assert (m.strain, m.step_index, m.active) == (gen.value(t), gen.step_index(t),
                                                          gen.active(t))
            assert _stamp_ns(m) == int(round(m.tick * DT * 1e9))
            assert m.header.frame_id == "sma_wire"
        assert not out[0].active and out[0].strain == 0.01 and out[0].step_index == 0
        assert {m.step_index for m in out} == {0, 1, 2, 3}
        # a lockstep re-send of strain(k) is answered with reference(k) again
        dup = feed([299])[0]
        assert dup == out[-1]
        assert node.diag.counters["duplicates_republished"] == 1
        # run-time: invalid values are refused with the reason, the old ones kept
        res = node.set_parameters(params(high=3.0))[0]
        assert not res.successful and "percent" in res.reason
        res = node.set_parameters(params(low=0.04))[0]  # low >= high
        assert not res.successful and "low" in res.reason
        res = node.set_parameters(params(kind="csv"))[0]  # csv without a file
        assert not res.successful and "csv_path" in res.reason
        assert node.params["high"] == 0.03 and node.generator.to_dict() == gen.to_dict()
        # a valid change rebuilds the generator; step_index keeps counting value changes
        # (several parameters at once: atomically, else each one is validated alone)
        res = node.set_parameters_atomically(params(kind="random", step_length=0.2, seed=5))
        assert res.successful, res.reason
        rnd = RandomSteps(step_length=0.2, low=0.01, high=0.03, delay=0.25, seed=5)
        out2 = feed(range(300, 500))
        assert [m.strain for m in out2] == [rnd.value(m.tick * DT) for m in out2]
        last = out[-1]
        for prev, m in zip([last, *out2], out2):
            assert m.step_index == prev.step_index + (m.strain != prev.strain)
        assert out2[0].step_index == last.step_index + 1
        # csv
        path = tmp_path / "ref.csv"
        path.write_text("time,value\n0.0,0.02\n2.6,0.025\n")
        res = node.set_parameters_atomically(params(kind="csv", csv_path=str(path)))
        assert res.successful, res.reason
        out3 = feed(range(500, 540))
        csv = CsvReference(path)
        assert [m.strain for m in out3] == [csv.value(m.tick * DT) for m in out3]
        assert {m.strain for m in out3} == {0.02, 0.025}
    finally:
        h.close()


def test_reference_node_refuses_invalid_start_values(ctx):
    for kw, match in (({"period": -1.0}, "period"), ({"high": 3.0}, "percent"),
                      ({"kind": "square", "time_high": 90.0}, "time_high"),
                      ({"kind": "csv"}, "csv_path"), ({"kind": "sine"}, "kind"),
                      ({"kind": "random", "low": 0.03, "high": 0.01}, "low")):
        with pytest.raises(ParameterError, match=match):
            ReferenceNode(context=ctx, parameter_overrides=params(**kw))


# ---- zone_selector_node -----------------------------------------------------------------
def _heating_sequence(n=360):
    """Synthetic estimate / strain / reference of a heating and a cooling: T1 up through
    the austenite transformation, then down; xi and the strain follow; the reference
    steps; a few bad samples."""
    seq = []
    for k in range(n):
        up = k < n // 2
        T1 = 50.0 + 0.25 * k if up else 50.0 + 0.25 * (n - k)
        t_aust = T1 - 200.0 / P.C_A
        xi = min(1.0, max(0.0, (P.A_F - t_aust) / (P.A_F - P.A_S)))
        y = 0.01 + 0.045 * xi + 2e-5 * math.sin(k)
        e = SimpleNamespace(T1=T1, T2=T1 - 15.0, xi_s=xi, xi_t=0.0, xi=xi, strain=y,
                            r_el=30.0, sigma=200.0 + 0.1 * math.sin(k / 5.0), h=15.0)
        ez = 1 if (up and 0.0 < xi < 1.0) else (2 if (not up and 0.0 < xi < 1.0) else 0)
        # d, a, h; then f (below the full-austenite strain), e, b on cooling, d; then g
        idx = 1 + (k >= 150) + (k >= 175) + (k >= 300)
        r = (0.03, 0.005, 0.04, 0.06)[idx - 1]
        seq.append([e, ez, y, r, idx])
    seq[100][0].T1 = math.nan  # rejected estimate
    seq[140][2] = math.nan  # rejected strain
    seq[160][1] = 7  # invalid estimator zone
    return seq


def test_zone_selector_node_equals_the_selector_bitwise(ctx):
    node = ZoneSelectorNode(context=ctx)
    h = Harness(ctx, node)
    pe = h.publisher(EstimatedState, "estimate")
    ps = h.publisher(StrainMeasurement, "strain")
    pr = h.publisher(StrainReference, "reference")
    got = h.recorder(ControlZoneMsg, "zone")
    zs = ZoneSelector(P)
    expected = []
    prev_index = None
    try:
        h.wait_connected()
        seq = _heating_sequence()
        for k, (e, ez, y, r, idx) in enumerate(seq):
            pr.publish(reference_msg(k, r, idx))  # any arrival order
            pe.publish(estimate_msg(k, e, ez))
            ps.publish(strain_msg(k, y))
            assert h.wait_len(got, k + 1), f"no zone for tick {k}"
            z = zs.update(e.T1, e.sigma, e.xi, e.xi_s, r - y, y,
                          reference_changed=prev_index is not None and idx != prev_index,
                          estimator_zone=ez)
            prev_index = idx
            expected.append((k, int(z), int(zs.transformation_zone), zs.held))
        assert [(m.tick, m.zone, m.transformation_zone, m.held) for m in got] == expected
        zones = {z for _, z, _, _ in expected}
        assert {Z.D, Z.A, Z.H, Z.F, Z.E, Z.B, Z.G} <= zones, zones
        assert any(held for *_, held in expected)
        assert all(_stamp_ns(m) == int(round(m.tick * DT * 1e9)) for m in got)
        c = node.diag.counters
        assert c["rejected_nonfinite_estimate"] == 1
        assert c["rejected_nonfinite_strain"] == 1
        assert c["invalid_estimator_zone"] == 1
        assert got[100].zone == got[99].zone and got[140].zone == got[139].zone  # kept
        # lockstep re-send of the last tick: the same zone again, the selector not stepped
        n = len(got)
        k = len(seq) - 1
        ps.publish(strain_msg(k, seq[k][2]))
        assert h.spin_until(lambda: len(got) > n)
        assert got[-1] == got[n - 1] and c["duplicates_republished"] == 1
        # parameters: refused with the reason, accepted ones keep the selector's state
        res = node.set_parameters(params(xi_tolerance=0.7))[0]
        assert not res.successful
        res = node.set_parameters(params(**{"model.A_S": 70.0}))[0]  # A_S > A_F
        assert not res.successful and "A_S" in res.reason
        zone_before, rate = node.selector.zone, node.selector.dT1
        res = node.set_parameters(params(hold_s=0.2))[0]
        assert res.successful and node.selector.hold_s == 0.2
        assert (node.selector.zone, node.selector.dT1) == (zone_before, rate)
    finally:
        h.close()


def test_zone_selector_node_refuses_invalid_start_values(ctx):
    with pytest.raises(ParameterError, match="hold_s"):
        ZoneSelectorNode(context=ctx, parameter_overrides=params(hold_s=-1.0))
    with pytest.raises(ParameterError, match="A_S"):
        ZoneSelectorNode(context=ctx, parameter_overrides=params(**{"model.A_S": 70.0}))


# ---- controller_node --------------------------------------------------------------------
def _controller_sequence(n):
    """Per tick: (zone, estimate, y, r, active, stale) cycling through every zone."""
    order = [Z.UNKNOWN, Z.D, Z.A, Z.H, Z.E, Z.B, Z.C, Z.F, Z.G, Z.A, Z.E]
    seq = []
    for k in range(n):
        zone = order[(k // 20) % len(order)]
        r = 0.03 if (k // 70) % 2 else 0.02
        y = r + 9e-4 * math.sin(k / 11.0) + 1e-5 * math.cos(3.0 * k)
        T1 = 60.0 + 20.0 * math.sin(k / 60.0) ** 2 + (40.0 if zone == Z.F else 0.0)
        # the estimated strain differs from the measured one (error_source matters)
        e = SimpleNamespace(T1=T1, T2=T1 - 12.0, xi_s=0.3, xi_t=0.1, xi=0.4,
                            strain=0.061 if zone == Z.G else y + 3e-5 * math.sin(k / 7.0),
                            r_el=28.0 + 0.01 * k, sigma=200.0, h=5.0 + 0.1 * k)
        seq.append([int(zone), e, y, r, k >= 10, False])
    return seq


def test_controller_node_equals_the_pids_bitwise(ctx):
    node = ControllerNode(context=ctx)
    assert node.controller.kind == "variable"
    # the defaults are the library's (the trim_contract_hold tuning of issue 15)
    assert node.controller.variable.gains == VariablePidGains()
    assert node.controller.variable.options == VariablePidOptions()
    assert node.controller.variable.options.error_source == "estimate"
    h = Harness(ctx, node)
    pubs = {"strain": h.publisher(StrainMeasurement, "strain"),
            "estimate": h.publisher(EstimatedState, "estimate"),
            "zone": h.publisher(ControlZoneMsg, "zone"),
            "reference": h.publisher(StrainReference, "reference")}
    cmds = h.recorder(VoltageCommand, "voltage_cmd")
    stats = h.recorder(ControllerStatus, "controller/status")
    vp = VariablePid(P)
    fp = FixedPid.from_params(P)
    seq = _controller_sequence(520)
    seq[40][2] = math.nan  # strain
    seq[60][1].h = math.nan  # estimate (variable: used)
    seq[80][5] = True  # stale estimate
    seq[420][1].T1 = math.inf  # estimate while fixed: not used by the fixed PID
    options_at, switch_at, gain_at = 200, 300, 400
    thesis_options = VariablePidOptions.thesis()

    def send(k, row):
        zone, e, y, r, active, stale = row
        pubs["zone"].publish(zone_msg(k, zone))
        pubs["reference"].publish(reference_msg(k, r, 1 + (k // 70), active))
        pubs["estimate"].publish(estimate_msg(k, e, 0, stale))
        pubs["strain"].publish(strain_msg(k, y))

    try:
        h.wait_connected()
        kind = "variable"
        expected = []
        for k, row in enumerate(seq):
            if k == options_at:
                # options at run time: refused with the reason, or applied at once
                res = node.set_parameters(params(**{"variable.error_source": "truth"}))[0]
                assert not res.successful and "error_source" in res.reason
                res = node.set_parameters(
                    params(**{"variable.contraction_overshoot": 0.01}))[0]
                assert not res.successful and "contraction_overshoot" in res.reason
                assert node.controller.variable.options == VariablePidOptions()
                res = node.set_parameters_atomically(params(**{
                    f"variable.{k}": v for k, v in thesis_options.to_dict().items()}))
                assert res.successful, res.reason
                assert node.controller.variable.options == thesis_options
                vp.set_options(thesis_options)
            if k == switch_at:
                res = node.set_parameters(params(controller="fixed"))[0]
                assert res.successful
                fp.handover(vp.integral_term)
                kind = "fixed"
            if k == gain_at:
                assert not node.set_parameters(params(kp=5.0))[0].successful
                bad = node.set_parameters(params(integral_min=0.5))[0]  # > integral_max
                assert not bad.successful and "integral_min" in bad.reason
                assert node.params["kp"] == -200.0 and node.controller.fixed.kp == -200.0
                assert node.set_parameters_atomically(params(kp=-300.0, ki=-30.0)).successful
                fp.set_gains(kp=-300.0, ki=-30.0)
            send(k, row)
            assert h.wait_len(cmds, k + 1), f"no command for tick {k}"
            zone, e, y, r, active, stale = row
            bad_input = not (math.isfinite(y) and math.isfinite(r))
            if kind == "variable":
                bad_input = bad_input or stale or not all(
                    math.isfinite(getattr(e, q)) for q in ("T1", "T2", "xi_s", "xi_t", "xi",
                                                           "strain", "r_el", "sigma", "h"))
            if bad_input or not active:
                v, status = 0.0, None
            elif kind == "variable":
                # the node passes the measured error (the guard and the clamp read it)
                v = vp.update(zone, vp.error_for(r, y, e), e,
                              measured_error=strain_error(r, y))
                status = vp.status()
            else:
                v, status = fp.update(r - y), fp.status()
            # the strain the acting controller compares with r (controller/status)
            used = vp.strain_for(y, e) if kind == "variable" else y
            expected.append((k, v, status, kind, zone, r, used, e))
        assert h.spin_until(lambda: len(stats) == len(seq))
        assert len(cmds) == len(seq)
        volts = []
        for cmd, st, (k, v, status, kind, zone, r, used, e) in zip(cmds, stats, expected):
            assert cmd.tick == st.tick == k
            assert cmd.voltage == v, f"tick {k}: {cmd.voltage} != {v}"  # bitwise
            assert 0.0 <= cmd.voltage <= P.V_SAT and not math.isnan(cmd.voltage)
            assert _stamp_ns(cmd) == int(round(k * DT * 1e9))
            assert (st.controller, st.zone, st.reference, st.voltage) == (kind, zone, r, v)
            if math.isfinite(used):
                assert (st.strain, st.error) == (used, r - used)
            if status is not None:
                assert (st.kp, st.ki, st.kd) == (status.kp, status.ki, status.kd)
                assert (st.integral, st.integral_term, st.saturated) == (
                    status.integral, status.integral_term, status.saturated)
            if v > 0.0:
                assert st.power == v * v / e.r_el
            volts.append(v)
        assert len(set(volts)) > 100, "the sequence exercises the controllers"
        # before the option change the variable PID acted on the estimated strain
        assert any(x[6] != seq[x[0]][2] for x in expected[10:options_at])
        assert max(volts) == P.V_SAT and min(volts) == 0.0
        assert {s.zone for s in stats} == set(range(9))
        assert expected[switch_at + 5][2].kp == -200.0  # the fixed PID acts after the switch
        assert stats[gain_at + 5].kp == -300.0
        c = node.diag.counters
        assert c["rejected_nonfinite_strain"] == 1
        assert c["rejected_nonfinite_estimate"] == 1
        assert c["stale_estimates"] == 1
        assert c["controller_switches"] == 1
        assert cmds[40].voltage == cmds[60].voltage == cmds[80].voltage == 0.0
        assert cmds[420].voltage == expected[420][1] and expected[420][2] is not None
        # lockstep duplicate: the command of that tick again, no second status
        n, ns = len(cmds), len(stats)
        k = len(seq) - 1
        pubs["strain"].publish(strain_msg(k, seq[k][2]))
        assert h.spin_until(lambda: len(cmds) > n)
        h.spin_for(0.05)
        assert cmds[-1] == cmds[n - 1] and len(stats) == ns
        assert c["duplicates_republished"] == 1
        # variable gains: validated together, refused with the reason, old values kept
        res = node.set_parameters(params(**{"variable.t2_cold": 95.0}))[0]
        assert not res.successful and "t2_cold" in res.reason
        assert node.controller.variable.gains.t2_cold == 20.0
        res = node.set_parameters(params(**{"variable.a_kp": -800.0}))[0]
        assert res.successful and node.controller.variable.gains.a_kp == -800.0
        res = node.set_parameters(params(controller="pid"))[0]
        assert not res.successful and node.controller.kind == "fixed"
    finally:
        h.close()


def test_controller_node_refuses_invalid_start_values(ctx):
    for kw, match in (({"kp": 1.0}, "kp"), ({"controller": "pid"}, "controller"),
                      ({"variable.h_low": 40.0}, "h_low"),
                      ({"variable.eps_max": 0.5}, "eps_max"),
                      ({"variable.error_source": "truth"}, "error_source"),
                      ({"variable.approach_tolerance": 0.01}, "approach_tolerance"),
                      ({"variable.contraction_overshoot": -1e-4}, "contraction_overshoot"),
                      ({"model.V_SAT": -1.0}, "V_SAT")):
        with pytest.raises(ParameterError, match=match):
            ControllerNode(context=ctx, parameter_overrides=params(**kw))


# ---- the three nodes in lockstep against the offline runner ------------------------------
def test_lockstep_graph_equals_the_offline_loop(ctx):
    """The test plays plant and estimator (the offline objects), the three nodes do the
    rest; voltages and zones equal the offline ClosedLoop bitwise. Nodes and loop run
    their defaults (the "trim_contract_hold" tuning since session 10): the variable PID
    acts on the estimated strain and
    overshoots the contraction, and the zone selector holds after the return."""
    from sma_controller.experiments.loop import ClosedLoop
    from sma_plant.model import Actuator

    ekf = pytest.importorskip("sma_ekf.filter")
    # a warm wire, 4.5 s: d, a (to r - 8e-4), h (approach at V_SAT, then 0 V), b (the
    # return elongation), h (hold at r), the step down at 4.1 s: d again
    n_ticks, t_inf = 900, 60.0
    ref_kw = dict(period=8.0, time_high=4.0, low=0.046, high=0.05, delay=0.1)

    def objects():
        plant = Actuator(P, sigma=200.0, h=35.0, t_inf=t_inf, noise=True, noise_seed=3)
        est = ekf.StateEstimator(P, sigma0=200.0, h0=35.0, t_inf=t_inf, dt=DT)
        return plant, est

    def offline_run(options=None):
        plant, est = objects()
        ctl = SwitchedController(P, "variable", variable=VariablePid(P, options=options))
        loop = ClosedLoop(plant, est, ctl, Square(**ref_kw), ZoneSelector(P))
        recs, modes = [], set()
        for _ in range(n_ticks):
            recs.append(loop.tick())
            modes.add(ctl.status().mode)
        return loop, recs, modes

    loop, offline, modes = offline_run()
    assert loop.controller.variable.options.error_source == "estimate"
    assert loop.zone_selector.hold_after_cooling and loop.zone_selector.error_deadband > 0.0
    # the return elongation goes on at 0 V ("approach") while the selector is in b
    # (return_across_zones, issue 15); with the P6 tuning zone b idles there instead
    assert {"full", "pid", "approach", "hold"} <= modes and "idle" not in modes, modes
    assert "idle" in offline_run(VariablePidOptions.p6())[2]
    # the options matter here: with those of thesis 9.1 the voltages differ
    thesis = offline_run(VariablePidOptions.thesis())[1]
    assert [r.voltage for r in thesis] != [r.voltage for r in offline]

    ref_params = params(kind="square", **ref_kw)
    nodes = [ReferenceNode(context=ctx, parameter_overrides=ref_params),
             ZoneSelectorNode(context=ctx), ControllerNode(context=ctx)]
    assert nodes[2].controller.variable.options == VariablePidOptions()
    h = Harness(ctx, *nodes)
    ps = h.publisher(StrainMeasurement, "strain")
    pe = h.publisher(EstimatedState, "estimate")
    cmds = h.recorder(VoltageCommand, "voltage_cmd")
    zones = h.recorder(ControlZoneMsg, "zone")
    plant, est = objects()
    try:
        h.wait_connected()
        # the estimator's zone input as the loop gives it: the selector's transformation
        # zone of tick k-1 (0 at k = 0), or None (the estimator's own choice)
        from_selector = loop.estimator_zone_from_selector
        voltage, zone_in = 0.0, (0 if from_selector else None)
        for k in range(n_ticks):
            y = plant.state.strain_measured
            e = est.step(voltage, y, zone_in)
            ps.publish(strain_msg(k, y))
            pe.publish(estimate_msg(k, e, int(e.zone), bool(e.stale)))
            assert h.wait_len(cmds, k + 1) and h.wait_len(zones, k + 1), f"tick {k}"
            voltage = cmds[k].voltage
            if from_selector:
                zone_in = zones[k].transformation_zone
            plant.step(voltage, DT)
        assert [c.voltage for c in cmds] == [r.voltage for r in offline]
        assert [z.zone for z in zones] == [r.zone for r in offline]
        assert {Z.D, Z.A, Z.H, Z.B} <= {r.zone for r in offline}
        assert len({r.voltage for r in offline}) > 50
    finally:
        h.close()
