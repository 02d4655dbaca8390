"""The bring-up's hardware swap: ``--plant serial --port PATH`` plans serial_driver_node in
the plant's place, real time only. (A full run on the emulator is what
``python -m sma_controller.bench_graph --plant serial`` does; it takes ~20 s, too long for
the suite.)"""

from __future__ import annotations

import pytest
import yaml

pytest.importorskip("rclpy")
pytest.importorskip("serial")

from sma_controller.graph import bringup  # noqa: E402


def test_dry_run_plans_the_driver_with_the_port(tmp_path, capsys):
    code = bringup.main(["p6_square", "--plant", "serial", "--port", "/tmp/some_board",
                         "--clock", "realtime", "--dry-run", "--log-dir", str(tmp_path)])
    assert code == 0
    out = capsys.readouterr().out
    line = next(ln for ln in out.splitlines() if ln.startswith("plant:"))
    assert "/serial_driver_node " in line
    params = yaml.safe_load((tmp_path / "params" / "plant.yaml").read_text())
    p = params["/**"]["ros__parameters"]
    assert p["port"] == "/tmp/some_board" and p["clock"] == "realtime"
    assert p["start_after_subscribers"] == 4


@pytest.mark.parametrize("args, why", [
    (["--plant", "serial", "--port", "/tmp/x", "--clock", "lockstep"], "real time only"),
    (["--plant", "serial", "--clock", "realtime"], "--port"),
])
def test_serial_plant_refuses_lockstep_and_needs_a_port(tmp_path, capsys, args, why):
    code = bringup.main(["p6_square", *args, "--dry-run", "--log-dir", str(tmp_path)])
    assert code == 2
    assert why in capsys.readouterr().err
