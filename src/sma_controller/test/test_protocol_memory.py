"""The runner's ``memory`` protocol (MODEL.md 6, issue 12) on a short run."""

from __future__ import annotations

import json

from sma_controller.experiments import runner as experiment
from sma_controller.experiments.protocols_memory import cases, dither_table, run_one


def test_cases_are_json_and_run_one_is_module_level():
    work = cases((200.0,), 5.0)
    assert json.loads(json.dumps(work)) == work
    kinds = {(c["kind"], c["memory"]) for c in work}
    assert kinds == {(k, m) for k in ("dither", "loop")
                     for m in ("return_point", "zone_entry", "return_point_crossing")}
    r = run_one(work[0])
    assert r["case"] == work[0] and 0.0 <= r["xi"] <= 1.0
    json.dumps(r)


def test_memory_protocol_short_run(tmp_path, capsys):
    """Registered in the runner; 20 s of each input at 200 MPa: the return-point rule is
    within every tolerance, the thesis rule is not (martensite window while cooling)."""
    assert "memory" in experiment.PROTOCOLS and "memory" in experiment.DESCRIPTIONS
    rc = experiment.main(["memory", "--out", str(tmp_path), "--seconds", "20",
                          "--sigmas", "200"])
    assert rc == 0
    doc = json.loads((tmp_path / "metrics.json").read_text())
    m = doc["metrics"]
    assert m["summary"]["return_point"]["dither_all_within"]
    assert m["summary"]["return_point"]["loop_all_within"]
    assert m["summary"]["return_point_crossing"]["dither_all_within"]
    assert m["summary"]["return_point_crossing"]["loop_all_within"]
    assert not m["summary"]["zone_entry"]["dither_all_within"]
    assert not m["summary"]["zone_entry"]["loop_all_within"]
    assert sorted(doc["figures"]) == ["memory_dither.png", "memory_loop.png"]
    assert "dither table" in capsys.readouterr().out
    assert len(dither_table(m["results"])) == len(m["dither_table"])
