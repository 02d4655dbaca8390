"""The offline experiment runner with the plant protocols P1 and P2 (shortened runs)."""

from __future__ import annotations

import json
import math

import pytest

from sma_controller.experiments import runner as experiment
from sma_plant.model import Parameters

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _png_ok(path):
    data = path.read_bytes()
    return data[:8] == PNG_MAGIC and len(data) > 5000


def _load(out):
    return json.loads((out / "metrics.json").read_text())


@pytest.fixture(scope="module")
def p1_doc(tmp_path_factory):
    out = tmp_path_factory.mktemp("p1")
    rc = experiment.main(["p1", "--out", str(out), "--heat-time", "15", "--duration", "60",
                          "--h", "35", "--voltage", "1.0", "--seed", "7"])
    assert rc == 0
    return out, _load(out)


def test_p1_metrics_json_envelope(p1_doc):
    out, doc = p1_doc
    for key in ("protocol", "description", "inputs", "model_parameters", "versions", "seeds",
                "metrics", "figures", "command", "created_utc"):
        assert key in doc, key
    assert doc["protocol"] == "p1"
    assert doc["inputs"]["sigma"] == 200.0 and doc["inputs"]["heat_time"] == 15.0
    assert doc["model_parameters"]["set"] == "thesis"
    assert doc["model_parameters"]["values"] == Parameters.thesis().to_dict()
    assert doc["versions"]["sma_controller"] != "" and "python" in doc["versions"]
    assert doc["seeds"] == {"noise": 7}
    assert (out / "metrics.json").read_text().startswith("{\n  ")  # pretty


def test_p1_metrics_are_sane(p1_doc):
    _, doc = p1_doc
    m = doc["metrics"]
    ex = m["expected"]
    assert m["full_austenite_reached"] and m["back_to_full_martensite"]
    assert ex["heating_onset_T1"] == pytest.approx(49.4 + 200 / 7.4)
    assert ex["cooling_completion_T1"] == pytest.approx(47 + (200 - 136.7) / 6.7)
    h, c = m["heating"], m["cooling"]
    assert abs(h["onset"]["T1"] - ex["heating_onset_T1"]) < 0.3
    assert abs(h["completion"]["T1"] - ex["heating_completion_T1"]) < 0.3
    assert abs(c["onset"]["T1"] - ex["cooling_onset_T1"]) < 0.3
    assert abs(c["completion"]["T1"] - ex["cooling_completion_T1"]) < 0.3
    assert (h["onset"]["T1"] < h["start_xi_0.99"]["T1"] < h["finish_xi_0.01"]["T1"]
            < h["completion"]["T1"])
    assert (c["onset"]["T1"] > c["start_xi_0.01"]["T1"] > c["finish_xi_0.99"]["T1"]
            > c["completion"]["T1"])
    assert h["completion"]["t"] < 15.0 < c["onset"]["t"] < c["completion"]["t"] < 60.0
    assert m["peak_T1"]["value"] > ex["heating_completion_T1"]
    assert m["peak_T1"]["value"] > m["peak_T2"]["value"] > 25.0
    s = m["strain"]
    assert s["initial"] == pytest.approx(0.0555, abs=1e-4)
    assert s["min"] < 0.006 < 0.05 < s["max"]
    e = m["energy_J"]
    assert e["electrical"] > 0 and abs(e["balance_residual_rel"]) < 0.005


def test_p1_figures(p1_doc):
    out, doc = p1_doc
    assert doc["figures"] == ["p1_strain_temperature.png", "p1_time.png"]
    for name in doc["figures"]:
        assert _png_ok(out / name)


def test_p2_short(tmp_path):
    out = tmp_path / "p2"
    rc = experiment.main(["p2", "--out", str(out), "--h-values", "20", "--tail", "1",
                          "--no-noise"])
    assert rc == 0
    doc = _load(out)
    assert doc["protocol"] == "p2"
    m = doc["metrics"]
    target = 56.6 + 200 / 7.4 + 4
    assert m["target_T1"] == pytest.approx(target)
    naked, coated = m["cases"]["h20"]["naked"], m["cases"]["h20"]["coated"]
    for c in (naked, coated):
        assert c["target_reached"]
        assert c["T1_at_switch_off"] >= target and c["T1_at_switch_off"] < target + 0.2
        assert 0 < c["heating_time_s"] < 60 and 0 < c["cooling_time_s"] < 300
        assert c["electrical_energy_J"] > 0 and math.isfinite(c["electrical_energy_J"])
        assert c["initial_cooling_rate_K_per_s"] < 0
        assert c["recovery_threshold_strain"] == pytest.approx(
            c["eps_min"] + 0.95 * (c["eps_rest"] - c["eps_min"]))
    assert naked["peak_T2"] is None and naked["T2_at_switch_off"] is None
    assert 25.0 < coated["peak_T2"] < target
    # thesis 5.4.4: the silicone slows heating and costs energy
    assert coated["heating_time_s"] > naked["heating_time_s"]
    assert coated["electrical_energy_J"] > naked["electrical_energy_J"]
    assert "thesis" in m and m["thesis"]["numbers"] is None
    assert set(m["thesis"]["claims_hold_here"]["h20"]) >= {"coating_slows_heating"}
    assert set(doc["seeds"]) == {"h20_naked", "h20_coated"}
    assert doc["figures"] == ["p2_h20.png"] and _png_ok(out / "p2_h20.png")


def test_params_option_dsc_and_yaml(tmp_path):
    out = tmp_path / "dsc"
    assert experiment.main(["p1", "--out", str(out), "--params", "dsc", "--heat-time", "1",
                            "--duration", "2", "--no-plots"]) == 0
    doc = _load(out)
    assert doc["model_parameters"]["values"]["D_A"] == 59780.0
    assert doc["figures"] == []
    yml = tmp_path / "m.yaml"
    Parameters.from_dict({"A_F": 58.0}).to_yaml(yml)
    out2 = tmp_path / "yaml"
    assert experiment.main(["p1", "--out", str(out2), "--params", str(yml), "--heat-time",
                            "1", "--duration", "2", "--no-plots"]) == 0
    doc = _load(out2)
    assert doc["model_parameters"]["values"]["A_F"] == 58.0
    assert doc["metrics"]["expected"]["heating_completion_T1"] == pytest.approx(58 + 200 / 7.4)


def test_registry_is_lazy_and_tolerates_missing_modules(tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(experiment.PROTOCOLS, "p99", "sma_controller.no_such_module")
    ok, why = experiment.available("p99")
    assert not ok and "no_such_module" in why
    assert experiment.main(["p99", "--out", str(tmp_path)]) == 2
    assert "no_such_module" in capsys.readouterr().err
    assert experiment.main(["--list"]) == 0
    listing = capsys.readouterr().out
    assert "p1" in listing and "p99" in listing and "not available" in listing
    assert experiment.available("p1") == (True, "")
    assert experiment.main(["nope"]) == 2


def test_jsonable():
    import numpy as np

    got = experiment.jsonable({"a": float("nan"), "b": (1, np.float64(2.5)), "c": np.int64(3),
                               "d": np.arange(2), "e": {1: float("inf")}, "f": None})
    assert got == {"a": None, "b": [1, 2.5], "c": 3, "d": [0, 1], "e": {"1": None}, "f": None}
    json.dumps(got, allow_nan=False)
