"""sma_controller.experiments.batch: the same short P3/P5 cases in this process, on a process pool
and
on a Dask LocalCluster give the same metrics; a failing case is reported with its
arguments and the others complete; progress; the runner's --jobs end to end."""

from __future__ import annotations

import io
import json
import subprocess
import sys
from dataclasses import replace

import pytest

from sma_controller.experiments import batch
from sma_controller.experiments.protocols_ekf import case_dicts, p3_cases, p5_cases, run_one

#: a few seconds of simulated time each (5 s conditioning, 12-15 s runs)
SHORT_P5 = dict(delay=5.0, duration=15.0)


def _cases():
    """P5 cases 1 and 3, P3 at h = 35 and, in the middle, a case with an invalid load
    h = -1 W/(m^2 K) (the plant refuses it)."""
    p5 = p5_cases(**SHORT_P5)
    specs = [p5[0], replace(p5[2], name="p5_bad_h", h=-1.0), p5[2],
             p3_cases(h=35.0, delay=2.0, duration=12.0)[0]]
    return case_dicts(specs)


def _check(results, cases):
    assert [r["name"] for r in results] == [c["name"] for c in cases]
    bad = results[1]
    assert batch.is_failure(bad)
    assert bad["error"] == "ValueError: h: must be > 0, got -1.0"
    assert bad["case"] == cases[1]  # its arguments, as given
    assert bad["index"] == 1
    assert any("Actuator" in line or "_check_positive" in line for line in bad["traceback"])
    assert batch.failures(results) == [bad]
    for r in (results[0], results[2], results[3]):
        assert not batch.is_failure(r)
        assert r["nis"]["samples"] > 1000


@pytest.fixture(scope="module")
def serial_results():
    cases = _cases()
    stream = io.StringIO()
    results = batch.run_cases(run_one, cases, jobs=1, label="t", progress=stream)
    return cases, results, stream.getvalue()


def test_in_process_and_progress(serial_results):
    cases, results, text = serial_results
    _check(results, cases)
    lines = text.splitlines()
    assert lines[0] == "[t] 4 case(s) in this process"
    done = [ln for ln in lines if " done, " in ln]
    assert [ln.split()[1] for ln in done] == ["1/4", "2/4", "3/4", "4/4"]
    assert all("elapsed, about" in ln and "left" in ln for ln in done)
    assert "p5_bad_h: FAILED; 1 failed" in done[1]
    assert "[t] case p5_bad_h FAILED: ValueError: h: must be > 0" in text
    assert '"h": -1.0' in text  # the arguments are printed
    assert lines[-1].startswith("[t] 4 case(s): 3 ok, 1 failed; elapsed ")
    assert "CPU time of the cases" in lines[-1] and "cores busy on average" in lines[-1]
    json.dumps(results, allow_nan=False)  # plain JSON


def test_process_pool_same_results(serial_results):
    cases, results, _ = serial_results
    stream = io.StringIO()
    pooled = batch.run_cases(run_one, cases, jobs=2, label="t", progress=stream)
    assert stream.getvalue().startswith("[t] 4 case(s) on 2 processes")
    _check(pooled, cases)
    assert json.dumps(pooled, sort_keys=True) == json.dumps(results, sort_keys=True)


def test_dask_local_cluster_same_results(serial_results):
    distributed = pytest.importorskip("distributed")
    cases, results, _ = serial_results
    cluster = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                       host="127.0.0.1", dashboard_address=None,
                                       protocol="tcp")
    try:
        assert cluster.scheduler_address.startswith("tcp://127.0.0.1:")
        stream = io.StringIO()
        remote = batch.run_cases(run_one, cases, dask=cluster.scheduler_address, label="t",
                                 progress=stream)
    finally:
        cluster.close()
    assert "on the Dask scheduler tcp://127.0.0.1:" in stream.getvalue()
    _check(remote, cases)
    assert json.dumps(remote, sort_keys=True) == json.dumps(results, sort_keys=True)


class _Tty(io.StringIO):
    def isatty(self):
        return True


def test_progress_on_a_terminal_rewrites_one_line():
    stream = _Tty()
    prog = batch.Progress(3, "x", stream)
    for name in ("a", "b", "c"):
        prog.update(name, {"ok": 1})
    text = stream.getvalue()
    assert text.count("\r") == 3 and text.endswith("\n") and text.count("\n") == 1
    assert "3/3 done" in text


def test_empty_and_argument_parsing():
    assert batch.run_cases(run_one, [], jobs=2, progress=None) == []
    import argparse

    ap = argparse.ArgumentParser()
    batch.add_batch_arguments(ap)
    ns = ap.parse_args([])
    assert ns.jobs == batch.default_jobs() and ns.dask is None
    assert ap.parse_args(["--jobs", "3", "--dask", "tcp://h:1"]).jobs == 3
    with pytest.raises(SystemExit):
        ap.parse_args(["--jobs", "0"])


def _experiment(tmp_path, name, *extra):
    out = tmp_path / name
    proc = subprocess.run([sys.executable, "-m", "sma_controller.experiment", "p5",
                           "--delay", "5", "--duration", "10", "--no-plots", "--out", str(out),
                           *extra], capture_output=True, text=True, timeout=110)
    return proc, out


def test_runner_jobs_end_to_end(tmp_path):
    """The runner's p5 (4 short cases) with --jobs 2: progress on stderr, metrics.json
    with every case and no failure; an invalid --h fails every case: exit status 1,
    failed_cases with the arguments (--jobs 1 against 2: test_bench_batch_...)."""
    p2, out2 = _experiment(tmp_path, "j2", "--jobs", "2")
    assert p2.returncode == 0, p2.stderr[-3000:]
    assert "[p5] 4 case(s) on 2 processes" in p2.stderr and "4/4 done" in p2.stderr
    d2 = json.loads((out2 / "metrics.json").read_text())
    assert d2["inputs"]["jobs"] == 2 and d2["inputs"]["dask"] is None
    assert d2["metrics"]["failed_cases"] == []
    assert [c["name"] for c in d2["metrics"]["cases"]] == [f"p5_case{i}" for i in (1, 2, 3, 4)]
    bad, outb = _experiment(tmp_path, "bad", "--jobs", "2", "--h", "-1")
    assert bad.returncode == 1
    assert "4 case(s) failed" in bad.stderr
    db = json.loads((outb / "metrics.json").read_text())
    assert [f["name"] for f in db["metrics"]["failed_cases"]] == [
        f"p5_case{i}" for i in (1, 2, 3, 4)]
    assert db["metrics"]["failed_cases"][0]["case"]["spec"]["h"] == -1.0


def _drop_wall_times(value):
    if isinstance(value, dict):
        return {k: _drop_wall_times(v) for k, v in value.items() if k != "wall_time_s"}
    if isinstance(value, list):
        return [_drop_wall_times(v) for v in value]
    return value


def test_p6_two_cases_jobs_2_same_as_jobs_1(tmp_path, capsys):
    """P6's square and random cases (12 s each) on two processes and in this process:
    the same metrics but for the wall times."""
    import argparse

    from sma_controller.experiments.protocols_control import run_p6
    from sma_plant.model import Parameters

    docs = []
    for jobs in (2, 1):
        ns = argparse.Namespace(reference=None, h=None, delay=5.0, duration=12.0,
                                step_length=3.0, tuning="p6", seed=3,
                                parameters=Parameters.thesis(), out=tmp_path, plots=False,
                                jobs=jobs, dask=None, sigma=200.0,
                                controllers=("variable", "fixed"))
        docs.append(batch._plain(run_p6(ns)))
    assert docs[0]["failed_cases"] == [] and set(docs[0]["cases"]) == {"square", "random"}
    assert _drop_wall_times(docs[0]) == _drop_wall_times(docs[1])
    err = capsys.readouterr().err
    assert "[p6] 2 case(s) on 2 processes" in err and "[p6] 2 case(s) in this process" in err


def test_bench_batch_pairs_jobs_and_checks_metrics(capsys):
    """bench_batch runs the runner with --jobs 1 and 2 back to back and compares them."""
    from sma_controller.experiments import bench_batch

    rc = bench_batch.main(["--jobs", "1", "2", "--", "p5", "--delay", "5", "--duration", "10",
                           "--no-plots"])
    out = capsys.readouterr().out
    assert rc == 0, out
    assert "repeat 0 --jobs 1: wall" in out and "repeat 0 --jobs 2: wall" in out
    assert "4 case(s), exit 0" in out
    assert "speed-up --jobs 2 vs --jobs 1 (wall time ratio, pair by pair): " in out
    assert "identical metrics in every run: yes" in out


def test_a_local_function_is_refused_for_a_pool():
    def local(case):
        return case

    with pytest.raises(TypeError, match="module-level function"):
        batch.run_cases(local, [{"a": 1}, {"a": 2}], jobs=2, progress=None)
    # in this process it is fine, and results are plain JSON
    assert batch.run_cases(local, [{"a": (1, 2)}], jobs=2, progress=None) == [{"a": [1, 2]}]


def test_memory_protocol_cases_same_on_a_pool():
    """The memory protocol's cases (5 s inputs at 200 MPa) on 2 processes = in-process."""
    from sma_controller.experiments import protocols_memory

    work = protocols_memory.cases((200.0,), 5.0)
    one = batch.run_cases(protocols_memory.run_one, work, jobs=1, progress=None)
    two = batch.run_cases(protocols_memory.run_one, work, jobs=2, progress=None)
    assert batch.failures(one) == [] and len(one) == len(work)
    assert json.dumps(two, sort_keys=True) == json.dumps(one, sort_keys=True)
