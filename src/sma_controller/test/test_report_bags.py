"""report.read_run on bags of two EstimatedState layouts: a bag recorded with the
installed definition reads with every field; a bag recorded before the issue-14 fields
were appended (dt_a_correction, ..., the stds after ``mismatch``) reads with its own
definition (stored in the MCAP schema), its fields intact, where the installed
definition cannot decode it."""

from __future__ import annotations

import math
import shutil
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("rosbags")
pytest.importorskip("sma_msgs.msg")

from rosbags.serde import SerdeError  # noqa: E402

from sma_controller.graph.recorder import BagWriter, _msg_dir, typestore  # noqa: E402
from sma_controller.graph.report import read_run  # noqa: E402

EST = "sma_msgs/msg/EstimatedState"
TOPIC = "/sma/estimate"


def _old_msg_dir(tmp: Path) -> Path:
    """The installed .msg files with EstimatedState cut after ``mismatch`` (its last
    field before issue 14's additions)."""
    out = tmp / "old_msg"
    shutil.copytree(_msg_dir(), out)
    lines = (out / "EstimatedState.msg").read_text().splitlines()
    end = next(i for i, ln in enumerate(lines) if ln.startswith("uint8 mismatch"))
    (out / "EstimatedState.msg").write_text("\n".join(lines[:end + 1]) + "\n")
    return out


def _estimate(store, tick: int, **values):
    """A rosbags EstimatedState of ``store``'s layout: zeros, then ``values``."""
    cls = store.types[EST]
    header = store.types["std_msgs/msg/Header"](
        stamp=store.types["builtin_interfaces/msg/Time"](sec=tick, nanosec=0),
        frame_id="sma_wire")
    kw = {}
    for name, f in cls.__dataclass_fields__.items():
        typ = str(f.type)
        kw[name] = (header if name == "header" else np.zeros(81) if "ndarray" in typ
                    else False if typ == "bool" else 0 if typ == "int" else 0.0)
    kw.update(tick=tick, **values)
    return cls(**kw)


def _write(path: Path, store, msgs) -> None:
    w = BagWriter(path, [(TOPIC, EST)], store=store)
    for m in msgs:
        w.write(TOPIC, 1_000_000 * int(m.tick), store.serialize_cdr(m, EST))
    w.close()


def test_a_bag_of_the_installed_layout_reads_every_field(tmp_path):
    store = typestore()
    _write(tmp_path / "bag", store, [
        _estimate(store, k, sigma=200.0 + k, dt_a_correction=0.25 * k,
                  t_inf_correction_std=math.nan, mismatch=k) for k in range(3)])
    est = read_run(tmp_path / "bag").messages["estimate"]
    assert sorted(est) == [0, 1, 2]
    assert [(m.sigma, m.dt_a_correction, m.mismatch) for m in est.values()] == [
        (200.0 + k, 0.25 * k, k) for k in range(3)]
    assert all(math.isnan(m.t_inf_correction_std) for m in est.values())


def test_a_bag_recorded_before_the_new_fields_reads_with_its_own_definition(tmp_path):
    old = typestore(_old_msg_dir(tmp_path))
    assert "dt_a_correction" not in old.types[EST].__dataclass_fields__
    msgs = [_estimate(old, k, sigma=190.0 + k, rho_correction=-0.01 * k,
                      dt_correction=math.nan, mismatch=2) for k in range(3)]
    _write(tmp_path / "bag", old, msgs)
    # the installed definition does not decode it (the case this reading is for)
    with pytest.raises(SerdeError):
        typestore().deserialize_cdr(old.serialize_cdr(msgs[0], EST), EST)
    est = read_run(tmp_path / "bag").messages["estimate"]
    assert sorted(est) == [0, 1, 2]
    for k, m in est.items():
        assert (m.tick, m.sigma, m.rho_correction, m.mismatch) == (k, 190.0 + k,
                                                                   -0.01 * k, 2)
        assert math.isnan(m.dt_correction) and not hasattr(m, "dt_a_correction")
