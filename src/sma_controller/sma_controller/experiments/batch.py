"""Batch runs of independent cases: in-process, on a local process pool, or on a Dask
distributed cluster, with the same results in the same order (no rclpy).

A protocol with several cases describes each one as a JSON-able dict (its seeds, model
parameter values and options included: nothing is drawn from global state in the worker)
and runs them with a module-level (picklable) function ``run_one(case) -> dict``::

    results = run_cases(run_one, cases, jobs=args.jobs, dask=args.dask, label="p5")

* ``jobs=1``: one after another in this process (no pool);
* ``jobs>1`` (``None``: ``os.cpu_count()``): a ``concurrent.futures`` process pool of
  ``min(jobs, len(cases))`` workers started with the ``forkserver`` context (``spawn``
  where there is no forkserver), so that no worker inherits threads or locks of the parent
  (numpy, BLAS, a ROS executor);
* ``dask="tcp://host:port"``: the cases are submitted to an existing Dask distributed
  scheduler (``dask[distributed]``); its workers must import the same workspace (the
  function is sent by reference, ``module.name``) and, if the protocol writes plots, see
  its output directory at the same path (or run with ``--no-plots``).

Every result is normalised to plain JSON types (:func:`sma_controller.experiments.runner.jsonable`:
tuples -> lists, numpy scalars -> floats, NaN/inf -> None) in the worker, so that the
three ways give equal lists. A case that raises does not stop the others: its entry is an
error record (:func:`error_record`: ``failed: true``, the case's name and arguments, the
exception and the last frames of its traceback), printed when it happens;
:func:`failures` lists them for the protocol's ``metrics.json`` (``failed_cases``), and the
experiment runner exits with status 1 at the end when any case failed.

Progress: one line per finished case on ``progress`` (a text stream, default
``sys.stderr``; ``None``: silent): cases done / total, elapsed time, the estimated time
left (elapsed / done x cases left) and the case's name; on a terminal the line is
rewritten in place (carriage return). The last line sums up: cases ok / failed, elapsed
time and the CPU time the cases took in their workers (their ratio: how many cores were
busy on average; on a shared machine with autogroup scheduling, all the processes of one
terminal session share one session's part of the CPU, so a pool speeds a run up only as
far as the machine has idle cores).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
import traceback
from collections.abc import Callable, Sequence
from typing import Any, TextIO

#: how many frames of a failing case's traceback its error record keeps
TRACEBACK_FRAMES = 6


class _Stderr:
    """The default progress stream: ``sys.stderr`` when the run starts (not at import,
    so that a redirected or captured stderr is used)."""

    def __repr__(self) -> str:
        return "sys.stderr"


STDERR: Any = _Stderr()


def default_jobs() -> int:
    """The number of cores (``os.cpu_count()``, at least 1)."""
    return max(1, os.cpu_count() or 1)


def add_batch_arguments(parser: argparse.ArgumentParser) -> None:
    """``--jobs N`` (default: the number of cores) and ``--dask ADDRESS``."""
    g = parser.add_argument_group("batch (cases in parallel; results do not depend on it)")
    g.add_argument("--jobs", type=_positive_int, default=default_jobs(), metavar="N",
                   help="processes running cases at once (default: the number of cores, "
                        f"{default_jobs()} here; 1: one after another in this process)")
    g.add_argument("--dask", default=None, metavar="ADDRESS",
                   help="run the cases on an existing Dask distributed scheduler, e.g. "
                        "tcp://host:8786 (its workers need this workspace installed; "
                        "--jobs is then ignored)")


def _positive_int(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if n < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {n}")
    return n


def case_name(case: Any, index: int) -> str:
    """The case's ``name`` entry, else ``#index``."""
    if isinstance(case, dict) and case.get("name") is not None:
        return str(case["name"])
    return f"#{index}"


def error_record(case: Any, exc: BaseException, index: int | None = None) -> dict[str, Any]:
    """The result entry of a case that raised ``exc``: its name and arguments (the case
    dict), the exception (type: message) and the last :data:`TRACEBACK_FRAMES` frames."""
    tb = traceback.extract_tb(exc.__traceback__)[-TRACEBACK_FRAMES:]
    rec: dict[str, Any] = {
        "failed": True,
        "name": case_name(case, -1 if index is None else index),
        "error": f"{type(exc).__name__}: {exc}",
        "traceback": [f"{f.filename}:{f.lineno} in {f.name}: {f.line}" for f in tb],
        "case": _plain(case),
    }
    if index is not None:
        rec["index"] = index
    return rec


def is_failure(result: Any) -> bool:
    """Whether ``result`` is an :func:`error_record`."""
    return isinstance(result, dict) and result.get("failed") is True and "error" in result


def failures(results: Sequence[Any]) -> list[dict[str, Any]]:
    """The error records among ``results`` (for ``metrics.json``'s ``failed_cases``)."""
    return [r for r in results if is_failure(r)]


def _plain(value: Any) -> Any:
    from sma_controller.experiments.runner import jsonable

    return jsonable(value)


def call_case(func: Callable[[dict[str, Any]], Any], case: dict[str, Any],
              index: int) -> Any:
    """Run ``func(case)`` (in the worker) and return its result as plain JSON types, or
    its :func:`error_record` if it raised."""
    try:
        return _plain(func(case))
    except Exception as exc:  # every failure becomes a record
        return error_record(case, exc, index)


def _timed_call(func: Callable[[dict[str, Any]], Any], case: dict[str, Any],
                index: int) -> tuple[Any, float]:
    """:func:`call_case` and the CPU time [s] the worker spent on it (for the progress
    summary only: never part of the result)."""
    c0 = time.process_time()
    result = call_case(func, case, index)
    return result, time.process_time() - c0


def _format_s(s: float | None) -> str:
    if s is None:
        return "?"
    s = max(0.0, s)
    if s < 60.0:
        return f"{s:.1f} s"
    m, s = divmod(int(round(s)), 60)
    if m < 60:
        return f"{m}:{s:02d}"
    h, m = divmod(m, 60)
    return f"{h}:{m:02d}:{s:02d}"


class Progress:
    """Cases done / total, elapsed and estimated time left, one line per finished case
    (rewritten in place with a carriage return when ``stream`` is a terminal)."""

    def __init__(self, total: int, label: str = "cases", stream: TextIO | None = STDERR,
                 how: str = ""):
        if stream is STDERR:
            stream = sys.stderr
        self.total = total
        self.label = label
        self.stream = stream
        self.done = 0
        self.failed = 0
        self.cpu_s = 0.0
        self.t0 = time.perf_counter()
        isatty = getattr(stream, "isatty", None)
        self.tty = bool(isatty()) if callable(isatty) else False
        self._width = 0
        if stream is not None and how:
            print(f"[{label}] {total} case(s) {how}", file=stream, flush=True)

    def update(self, name: str, result: Any, cpu_s: float = 0.0) -> None:
        self.done += 1
        self.cpu_s += cpu_s
        failed = is_failure(result)
        self.failed += failed
        if self.stream is None:
            return
        elapsed = time.perf_counter() - self.t0
        left = elapsed / self.done * (self.total - self.done)
        line = (f"[{self.label}] {self.done}/{self.total} done, {_format_s(elapsed)} "
                f"elapsed, about {_format_s(left)} left ({name}"
                + (": FAILED" if failed else "")
                + (f"; {self.failed} failed" if self.failed else "") + ")")
        if failed:
            if self.tty and self._width:
                self.stream.write("\n")
            self.stream.write(f"[{self.label}] case {name} FAILED: {result['error']}\n"
                              f"    arguments: {_short(result.get('case'))}\n"
                              + "".join(f"    {t}\n" for t in result.get("traceback", [])))
            self._width = 0
        if self.tty:
            self.stream.write("\r" + line.ljust(self._width))
            self._width = len(line)
            if self.done == self.total:
                self.stream.write("\n")
        else:
            self.stream.write(line + "\n")
        self.stream.flush()

    def summary(self) -> str:
        """``[label] N case(s): k ok, f failed; elapsed E s, CPU time of the cases C s
        (C/E cores busy on average)``; the last line of a run (also when nothing else is
        shown, e.g. from a benchmark reading stderr)."""
        elapsed = time.perf_counter() - self.t0
        busy = self.cpu_s / elapsed if elapsed > 0 else 0.0
        return (f"[{self.label}] {self.done} case(s): {self.done - self.failed} ok, "
                f"{self.failed} failed; elapsed {elapsed:.2f} s, CPU time of the cases "
                f"{self.cpu_s:.2f} s ({busy:.2f} cores busy on average)")


def _short(case: Any, limit: int = 2000) -> str:
    """The case as one JSON line for the progress stream; a nested mapping of more than 8
    numbers (a model parameter set) is shown as its size (metrics.json has it all)."""
    import json

    def brief(v: Any) -> Any:
        if isinstance(v, dict):
            if len(v) > 8 and all(isinstance(x, (int, float)) for x in v.values()):
                return f"{{{len(v)} numbers}}"
            return {k: brief(x) for k, x in v.items()}
        return v

    text = json.dumps(brief(case), sort_keys=True)
    return text if len(text) <= limit else text[:limit] + " ..."


def _check_picklable(func: Any) -> None:
    import pickle

    try:
        pickle.dumps(func)
    except Exception as exc:
        raise TypeError(f"batch.run_cases: {func!r} cannot be sent to another process "
                        f"(use a module-level function): {exc}") from exc


def _mp_context():
    import multiprocessing

    methods = multiprocessing.get_all_start_methods()
    return multiprocessing.get_context("forkserver" if "forkserver" in methods else "spawn")


def run_cases(func: Callable[[dict[str, Any]], Any], cases: Sequence[dict[str, Any]], *,
              jobs: int | None = None, dask: str | None = None, label: str = "cases",
              progress: TextIO | None = STDERR) -> list[Any]:
    """``[func(case) for case in cases]`` as plain JSON types, in case order, run in this
    process (``jobs=1``), on a process pool (``jobs>1``; ``None``: the number of cores) or
    on the Dask scheduler at ``dask``; a case that raises gives its :func:`error_record`
    and the others still run. ``func`` must be a module-level function (picklable)."""
    cases = list(cases)
    n = len(cases)
    results: list[Any] = [None] * n
    if n == 0:
        return results
    jobs = default_jobs() if jobs is None else int(jobs)
    if jobs < 1:
        raise ValueError(f"jobs must be >= 1, got {jobs}")
    if dask:
        how = f"on the Dask scheduler {dask}"
    elif jobs == 1 or n == 1:
        how = "in this process"
    else:
        how = f"on {min(jobs, n)} processes"
    if dask or (jobs > 1 and n > 1):
        _check_picklable(func)
    prog = Progress(n, label, progress, how)

    def done(i: int, result: Any, cpu_s: float = 0.0) -> None:
        results[i] = result
        prog.update(case_name(cases[i], i), result, cpu_s)

    if dask:
        _run_dask(func, cases, dask, done)
    elif jobs == 1 or n == 1:
        for i, case in enumerate(cases):
            done(i, *_timed_call(func, case, i))
    else:
        _run_pool(func, cases, min(jobs, n), done)
    if prog.stream is not None:
        print(prog.summary(), file=prog.stream, flush=True)
    return results


def _run_pool(func, cases, workers: int, done) -> None:
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

    pool = ProcessPoolExecutor(max_workers=workers, mp_context=_mp_context())
    try:
        pending = {pool.submit(_timed_call, func, case, i): i for i, case in enumerate(cases)}
        while pending:
            finished, _ = wait(pending, return_when=FIRST_COMPLETED)
            for fut in finished:
                i = pending.pop(fut)
                try:
                    result, cpu_s = fut.result()
                except Exception as exc:  # a dead worker, unpicklable data
                    result, cpu_s = error_record(cases[i], exc, i), 0.0
                done(i, result, cpu_s)
    except BaseException:
        # Ctrl-C or an error here: drop the cases not started, do not wait for them
        pool.shutdown(wait=False, cancel_futures=True)
        raise
    pool.shutdown(wait=True)


def _run_dask(func, cases, address: str, done) -> None:
    try:
        from distributed import Client, as_completed
    except ImportError as exc:  # pragma: no cover - dask is in requirements.txt
        raise RuntimeError(f"--dask needs dask[distributed]: {exc}") from exc
    with Client(address, set_as_default=False) as client:
        futures = [client.submit(_timed_call, func, case, i, pure=False)
                   for i, case in enumerate(cases)]
        index = {f.key: i for i, f in enumerate(futures)}
        for fut in as_completed(futures, loop=client.loop):
            i = index[fut.key]
            try:
                result, cpu_s = fut.result()
            except Exception as exc:  # a lost worker, a scheduler error
                result, cpu_s = error_record(cases[i], exc, i), 0.0
            done(i, result, cpu_s)
            fut.release()


__all__ = ["Progress", "add_batch_arguments", "call_case", "case_name", "default_jobs",
           "error_record", "failures", "is_failure", "run_cases"]
