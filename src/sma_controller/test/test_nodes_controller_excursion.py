"""controller_node's calibration excursion (issue 14; ``excursion.*``) in-process (own
Context, one executor): while the reference is not active the node outputs
``excursion.voltage`` exactly on the ticks k with start <= k t_s < start + duration and
0 V on the others, without stepping the controller; the non-finite-input rule (and, with
the variable PID, a bad or stale estimate or zone) gives 0 V inside the excursion too;
after the reference becomes active the controller's output, bitwise (the excursion cut
there); counted on /diagnostics; the status shows the voltage; descriptors, refusals at
start and at run time, and the run-time end of an excursion."""

from __future__ import annotations

import math
import sys
from pathlib import Path
from types import SimpleNamespace

import pytest

rclpy = pytest.importorskip("rclpy")
pytest.importorskip("sma_msgs.msg")

from sma_msgs.msg import ControllerStatus, EstimatedState, StrainMeasurement  # noqa: E402
from sma_msgs.msg import ControlZone as ControlZoneMsg  # noqa: E402
from sma_msgs.msg import StrainReference, VoltageCommand  # noqa: E402

from sma_controller.control.pid import FixedPid, SwitchedController, VariablePid  # noqa: E402
from sma_controller.control.zones import ControlZone  # noqa: E402
from sma_controller.nodes.controller_node import ControllerNode  # noqa: E402
from sma_plant.model import Parameters  # noqa: E402
from sma_plant.ros import testing  # noqa: E402
from sma_plant.ros.node_util import ParameterError  # noqa: E402
from sma_plant.ros.testing import Harness, params  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_nodes_controller import (  # noqa: E402
    estimate_msg,
    reference_msg,
    strain_msg,
    zone_msg,
)

P = Parameters.thesis()
DT = 0.005
pytestmark = pytest.mark.timeout(60)
ctx = testing.ctx  # the rclpy Context fixture

# 0.1 + 0.2 is 0.30000000000000004 > 60 * 0.005 = 0.3: tick 60 is outside only by the
# 1e-9 s tolerance (PulseTrain's), so the excursion has round(DURATION / DT) = 40 ticks
START, DURATION, LEVEL = 0.1, 0.2, 0.8
FIRST, END = 20, 60  # the excursion's ticks: FIRST .. END - 1
ACTIVE_AT = 80  # the reference becomes active here
N_TICKS = 110
BAD_STRAIN, BAD_REFERENCE, STALE, BAD_ZONE, BAD_ESTIMATE = 30, 34, 40, 45, 50


def _inputs(k: int) -> tuple[int, SimpleNamespace, float, float, bool, bool]:
    """(zone, estimate, y, r, active, stale) of tick k, the problem ticks included."""
    y = 0.045 - 0.004 * math.sin(k / 9.0)
    r = 0.04
    zone = int((ControlZone.A, ControlZone.B, ControlZone.H)[(k // 20) % 3])
    e = SimpleNamespace(T1=70.0 + 0.1 * k, T2=60.0, xi_s=0.5, xi_t=0.0, xi=0.5,
                        strain=y + 1e-5, r_el=28.0, sigma=200.0, h=15.0)
    stale = k == STALE
    if k == BAD_STRAIN:
        y = math.nan
    if k == BAD_REFERENCE:
        r = math.inf
    if k == BAD_ZONE:
        zone = 12
    if k == BAD_ESTIMATE:
        e.h = math.nan
    return zone, e, y, r, k >= ACTIVE_AT, stale


@pytest.mark.parametrize("kind", ["fixed", "variable"])
def test_excursion_voltage_on_its_ticks_then_the_controller(ctx, kind):
    node = ControllerNode(context=ctx, parameter_overrides=params(**{
        "controller": kind, "excursion.start": START, "excursion.duration": DURATION,
        "excursion.voltage": LEVEL}))
    h = Harness(ctx, node)
    pubs = {"strain": h.publisher(StrainMeasurement, "strain"),
            "estimate": h.publisher(EstimatedState, "estimate"),
            "zone": h.publisher(ControlZoneMsg, "zone"),
            "reference": h.publisher(StrainReference, "reference")}
    cmds = h.recorder(VoltageCommand, "voltage_cmd")
    stats = h.recorder(ControllerStatus, "controller/status")
    # the oracle: the cores, stepped on the active ticks only (as the offline loop does)
    oracle = SwitchedController(P, kind, FixedPid.from_params(P), VariablePid(P))
    try:
        h.wait_connected()
        expected = []
        for k in range(N_TICKS):
            zone, e, y, r, active, stale = _inputs(k)
            pubs["zone"].publish(zone_msg(k, zone))
            pubs["reference"].publish(reference_msg(k, r, 0 if not active else 1, active))
            pubs["estimate"].publish(estimate_msg(k, e, 0, stale))
            pubs["strain"].publish(strain_msg(k, y))
            assert h.wait_len(cmds, k + 1), f"no command for tick {k}"
            bad = not (math.isfinite(y) and math.isfinite(r))
            if kind == "variable":
                bad = bad or stale or zone > 8 or not math.isfinite(e.h)
            if bad:
                v = 0.0
            elif not active:
                v = LEVEL if FIRST <= k < END else 0.0
            else:
                v = oracle.command(k * DT, r, y, zone, e)
            expected.append(v)
        assert h.spin_until(lambda: len(stats) == N_TICKS)
        got = [c.voltage for c in cmds]
        assert got == expected  # bitwise
        assert [s.voltage for s in stats] == expected  # the status shows it
        # the excursion's ticks exactly (integer ticks, the 1e-9 s tolerance at the end)
        assert END * DT < START + DURATION
        inactive = range(ACTIVE_AT)
        on = [k for k in inactive if got[k] == LEVEL]
        problems = {BAD_STRAIN, BAD_REFERENCE} | (
            {STALE, BAD_ZONE, BAD_ESTIMATE} if kind == "variable" else set())
        assert on == [k for k in range(FIRST, END) if k not in problems]
        assert all(got[k] == 0.0 for k in inactive if k not in on)
        # while inactive the controller is not stepped: no gains; after, the controller
        assert all(s.kp == 0.0 and s.ki == 0.0 for s in stats[:ACTIVE_AT])
        if kind == "fixed":
            assert all((s.kp, s.ki) == (-200.0, -20.0) for s in stats[ACTIVE_AT:])
        st = stats[FIRST + 1]
        assert st.power == LEVEL * LEVEL / 28.0
        c = node.diag.counters
        assert c["excursion_ticks"] == len(on)
        assert c["rejected_nonfinite_strain"] == c["rejected_nonfinite_reference"] == 1
        diag = node._diag_values()
        assert diag["excursion"].startswith("0.8 V over [0.1, 0.3) s")
    finally:
        h.close()


def test_excursion_parameters_descriptors_refusals_and_run_time_changes(ctx):
    for kw, match in (({"excursion.start": -1.0}, "excursion.start"),
                      ({"excursion.duration": -0.5}, "excursion.duration"),
                      ({"excursion.voltage": 11.0}, "excursion.voltage"),
                      ({"excursion.duration": 10.0, "excursion.voltage": 1.5},
                       "above model.V_SAT"),
                      ({"excursion.duration": 10.0, "model.V_SAT": 0.5}, "above model.V_SAT"),
                      ({"excursion.start": math.inf}, "excursion.start"),
                      ({"excursion.duration": 1}, None)):  # an int is widened, accepted
        if match is None:
            n = ControllerNode(context=ctx, parameter_overrides=params(**kw))
            assert n.excursion is not None and n.excursion.pulses == [(0.0, 1.0)]
            n.destroy_node()
            continue
        with pytest.raises(ParameterError, match=match):
            ControllerNode(context=ctx, parameter_overrides=params(**kw))
    node = ControllerNode(context=ctx, parameter_overrides=params(controller="fixed"))
    h = Harness(ctx, node)
    pubs = {"strain": h.publisher(StrainMeasurement, "strain"),
            "estimate": h.publisher(EstimatedState, "estimate"),
            "zone": h.publisher(ControlZoneMsg, "zone"),
            "reference": h.publisher(StrainReference, "reference")}
    cmds = h.recorder(VoltageCommand, "voltage_cmd")
    try:
        # the defaults: no excursion; ranges in the descriptors, changeable at run time
        assert node.excursion is None and node._diag_values()["excursion"] == "none"
        d = {x.name: x for x in node.describe_parameters(
            ["excursion.start", "excursion.duration", "excursion.voltage"])}
        for name, high in (("excursion.start", 1e6), ("excursion.duration", 1e6),
                           ("excursion.voltage", 10.0)):
            rng = d[name].floating_point_range[0]
            assert (rng.from_value, rng.to_value) == (0.0, high) and not d[name].read_only
        # refused at run time with the reason, the old values kept
        res = node.set_parameters_atomically(params(**{"excursion.duration": 1.0,
                                                       "excursion.voltage": 1.2}))
        assert not res.successful and "above model.V_SAT" in res.reason
        assert node.excursion is None and node.params["excursion.duration"] == 0.0
        assert node.set_parameters(params(**{"excursion.start": -0.1}))[0].successful is False
        # set at run time: 0.05 .. 1.05 s at 1 V (V_SAT)
        res = node.set_parameters_atomically(params(**{"excursion.start": 0.05,
                                                       "excursion.duration": 1.0}))
        assert res.successful, res.reason
        # V_SAT may not fall below the excursion's voltage while there is one
        res = node.set_parameters(params(**{"model.V_SAT": 0.9}))[0]
        assert not res.successful and "above model.V_SAT" in res.reason
        h.wait_connected()
        fp = FixedPid.from_params(P)  # the oracle of the active ticks
        stop_at, again_at, active_at = 20, 25, 30
        expected = []
        for k in range(45):
            if k == stop_at:  # an operator ends the excursion early
                assert node.set_parameters(params(**{"excursion.duration": 0.0}))[0].successful
            if k == again_at:  # and starts it again, past the reference's start: cut there
                assert node.set_parameters(params(**{"excursion.duration": 1.0}))[0].successful
            active = k >= active_at
            y, r = 0.05, (0.048 if active else 0.01)
            e = SimpleNamespace(T1=40.0, T2=35.0, xi_s=1.0, xi_t=0.0, xi=1.0, strain=y,
                                r_el=30.0, sigma=200.0, h=15.0)
            pubs["zone"].publish(zone_msg(k, int(ControlZone.A)))
            pubs["reference"].publish(reference_msg(k, r, int(active), active))
            pubs["estimate"].publish(estimate_msg(k, e))
            pubs["strain"].publish(strain_msg(k, y))
            assert h.wait_len(cmds, k + 1), f"no command for tick {k}"
            if active:
                expected.append(fp.update(r - y))
            else:
                expected.append(1.0 if 10 <= k < stop_at or again_at <= k else 0.0)
        got = [c.voltage for c in cmds]
        assert got == expected
        assert 0.0 < got[active_at] < 1.0  # the controller's, not the excursion's
        assert node.diag.counters["excursion_ticks"] == (stop_at - 10) + (active_at - again_at)
    finally:
        h.close()
