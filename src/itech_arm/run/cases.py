"""A study as a list of cases, run one after another, across the machine's cores, or on a Dask cluster.

A study (the teaching study of Section 5.1.4, the regions, the unknown normal, the collision parts of ``sim
collide``, a contact sweep) is a handful to hundreds of simulations that share nothing but their inputs. Each is
a :class:`Case`: a module-level function and the arguments that describe it (setups, names, seeds: small and
picklable), the keys of the cases whose results it takes (stage 2 takes its stage-1 recording), and the run
directory it writes. :func:`run_cases` runs them

* in this process (``workers=1``): the reference, and what every other way must reproduce;
* in ``workers`` processes of this machine (default: every core), each case as soon as the cases it needs are
  done; results are identical to the serial run's, since every case carries its own seeds;
* on a Dask distributed cluster (``cluster="tcp://scheduler:8786"``): only the case's description is shipped;
  the worker runs it in a temporary directory and sends back the result and the run directory's files, which
  are written here under the case's ``out`` (see docs/speed.md for a real cluster and what a case costs).

One progress bar covers the whole study (cases done, and simulated seconds where the loop can report them).
Ctrl-C stops every worker (its SIGINT is ignored, the pool terminated, the cluster's tasks cancelled) and raises
:class:`StudyInterrupted` with the results of the cases that finished: their run directories are complete (files
are written atomically), so the caller writes a partial summary and exits 130.

A case's run directory gets its Rerun recording (``run.rrd``) as this process's would: the setting here (the
command's ``--no-rrd``, :func:`itech_arm.run.recording.session`, ``$ITECH_ARM_RRD``) goes with every case to
the process that runs it (:func:`itech_arm.run.recording.recordings` there).
"""

from __future__ import annotations

import importlib
import multiprocessing as mp
import os
import pickle
import queue
import shutil
import signal
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

from itech_arm.files import atomic_open

if TYPE_CHECKING:  # (the arm, and Pinocchio with it, only where a case runs: the CLI's parser imports this module)
    from itech_arm.arm import Arm
    from itech_arm.model.description import ArmDescription

T = TypeVar("T")


@dataclass(frozen=True)
class Case:
    """One case of a study: ``fn(*args, *[results of needs], out=out)`` (``out`` only when given).

    ``fn`` must be a module-level function (processes and cluster workers import it by name) and ``args`` its
    description: what the case needs to run, every seed included. ``out`` is the run directory the case writes
    (its files come back from a cluster worker into it)."""

    key: str
    fn: Callable[..., Any]
    args: tuple[Any, ...] = ()
    needs: tuple[str, ...] = ()
    out: Path | None = None


class StudyInterrupted(KeyboardInterrupt):
    """Ctrl-C during a study: every worker stopped. ``done`` maps the keys of the cases that finished to their
    results (their run directories are complete); ``total`` is how many cases the study had; ``summary`` the
    partial summary the study wrote, if it wrote one."""

    def __init__(self, done: dict[str, Any], total: int) -> None:
        super().__init__(f"interrupted after {len(done)} of {total} cases")
        self.done = done
        self.total = total
        self.summary: Path | None = None


class ClusterUnreachableError(ConnectionError):
    """No Dask scheduler answers at the address given."""


_arms: dict[bytes, Arm] = {}


def arm_of(description: ArmDescription) -> Arm:
    """The :class:`~itech_arm.arm.Arm` of a description (what a case carries instead of the arm), built once
    per process."""
    from itech_arm.arm import Arm

    key = pickle.dumps(description)
    arm = _arms.get(key)
    if arm is None:
        arm = _arms[key] = Arm(description)
    return arm


def default_workers() -> int:
    """The cores this process may run on."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # (no affinity outside Linux)
        return max(1, os.cpu_count() or 1)


def run_cases(
    cases: Sequence[Case],
    *,
    workers: int | None = None,
    cluster: str | None = None,
    progress: bool = False,
    label: str = "study",
    timings: dict[str, Timing] | None = None,
    preload: Sequence[str] = (),
) -> dict[str, Any]:
    """Run every case; returns ``{key: result}`` in the cases' order. ``workers``: processes on this machine
    (None: every core; 1: this process); ``cluster``: a Dask scheduler's address (then ``workers`` is ignored).
    A failing case stops the study and its error is raised; Ctrl-C raises :class:`StudyInterrupted`.
    ``timings``, if given, receives each case's :class:`Timing`; ``preload``: modules the cases import lazily
    (``scipy.signal``), imported once before the workers start instead of once in each.

    >>> import operator
    >>> cs = [Case("a", operator.add, (1, 2)), Case("b", operator.mul, (10,), needs=("a",))]
    >>> run_cases(cs, workers=1)
    {'a': 3, 'b': 30}
    """
    _check(cases)
    times: dict[str, Timing] = {} if timings is None else timings
    n = min(workers or default_workers(), len(cases))
    parallel = cluster is None and n > 1 and width(cases) > 1  # (a chain gains nothing from processes)
    ctx = _context(sorted({c.fn.__module__ for c in cases} | {__name__, *preload})) if parallel else None
    with _Bar(len(cases), progress, label) as bar:  # (after the context: the bar starts a thread)
        if cluster is not None:
            done = _on_cluster(cases, cluster, bar, times)
        elif ctx is None:
            done = _serial(cases, bar, times)
        else:
            done = _in_processes(cases, ctx, n, bar, times)
    return {c.key: done[c.key] for c in cases}


def run_study(
    cases: Sequence[Case],
    summarize: Callable[[dict[str, Any], StudyInterrupted | None], T],
    **where: Any,
) -> T:
    """:func:`run_cases`, then ``summarize(results, None)``; on Ctrl-C ``summarize(finished, interrupted)`` (it
    writes the partial summary and may set ``interrupted.summary``) before :class:`StudyInterrupted` goes on.
    ``where``: :func:`run_cases`'s ``workers``, ``cluster``, ``progress``, ``label``, ``preload``."""
    try:
        done = run_cases(cases, **where)
    except StudyInterrupted as stop:
        summarize(stop.done, stop)
        raise
    return summarize(done, None)


def width(cases: Sequence[Case]) -> int:
    """The most cases that can run at once: the largest number at one depth of the needs.

    >>> width([Case("a", print), Case("b", print, needs=("a",)), Case("c", print, needs=("a",))])
    2
    """
    depth: dict[str, int] = {}
    for c in cases:
        depth[c.key] = 1 + max((depth[k] for k in c.needs), default=-1)
    counts: dict[int, int] = {}
    for d in depth.values():
        counts[d] = counts.get(d, 0) + 1
    return max(counts.values(), default=0)


def _check(cases: Sequence[Case]) -> None:
    seen: set[str] = set()
    for c in cases:
        if c.key in seen:
            raise ValueError(f"two cases are called {c.key!r}")
        missing = [k for k in c.needs if k not in seen]
        if missing:
            raise ValueError(f"case {c.key!r} needs {', '.join(missing)}, which no earlier case makes")
        seen.add(c.key)


def call(case: Case, inputs: Sequence[Any]) -> Any:
    """Run one case with the results it needs."""
    if case.out is None:
        return case.fn(*case.args, *inputs)
    return case.fn(*case.args, *inputs, out=case.out)


@dataclass(frozen=True)
class Timing:
    """Where and when a case ran: its start (``time.time()``, s), wall and CPU seconds, the process."""

    start: float
    wall: float
    cpu: float
    pid: int


def timed_call(case: Case, inputs: Sequence[Any]) -> tuple[Any, Timing]:
    """:func:`call`, with its :class:`Timing`."""
    t0, w0, c0 = time.time(), time.perf_counter(), time.process_time()
    value = call(case, inputs)
    return value, Timing(t0, time.perf_counter() - w0, time.process_time() - c0, os.getpid())


# --- one after another -------------------------------------------------------------------------------------------
def recording_on() -> bool:
    """Whether this process's run directories get their Rerun recording (what a case's worker is told):
    :func:`itech_arm.run.recording.enabled` once that module is loaded (a session set it), else
    ``$ITECH_ARM_RRD``."""
    recording = sys.modules.get("itech_arm.run.recording")
    if recording is not None:
        return bool(recording.enabled())
    return os.environ.get("ITECH_ARM_RRD", "1") != "0"


def _recorded_call(case: Case, inputs: Sequence[Any], rrd: bool) -> tuple[Any, Timing]:
    """:func:`timed_call` in a worker, its run directory recorded only if ``rrd`` (the study's setting)."""
    from itech_arm.run import recording

    with recording.recordings(rrd):
        return timed_call(case, inputs)


def _serial(cases: Sequence[Case], bar: _Bar, times: dict[str, Timing]) -> dict[str, Any]:
    from itech_arm.run import loop

    done: dict[str, Any] = {}
    with loop.reporting_ticks(bar.ticks):
        for c in cases:
            try:
                done[c.key], times[c.key] = timed_call(c, [done[k] for k in c.needs])
            except KeyboardInterrupt:
                raise StudyInterrupted(done, len(cases)) from None
            bar.case_done()
    return done


# --- across this machine's cores ---------------------------------------------------------------------------------
_counter: Any = None  # in a worker: the study's shared count of simulated ticks
_started: Any = None  # in a worker: where it says which case it runs (key, pid)


def _worker_init(counter: Any, started: Any) -> None:
    """A worker ignores Ctrl-C (the study stops it), reports its ticks to the study's counter and the cases it
    starts to the study."""
    global _counter, _started
    from itech_arm.run import loop  # (here, as in _serial: the CLI's parser imports this module without numpy)

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _counter, _started = counter, started
    loop.report_ticks(_count)


def _count(ticks: int) -> None:
    with _counter.get_lock():
        _counter.value += ticks


def _in_worker(payload: bytes) -> tuple[Any, Timing]:
    """Run a pickled (case, inputs, recordings on) in a worker. The case is unpickled here, not by the pool, so
    that one that cannot be (a function the worker cannot import) fails as this case's error instead of losing
    the task."""
    case, inputs, rrd = pickle.loads(payload)
    _started.put((case.key, os.getpid()))
    return _recorded_call(case, inputs, rrd)


def _alive(pid: int) -> bool:
    """Whether process ``pid`` runs (a zombie does not)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    try:
        with open(f"/proc/{pid}/stat", encoding="ascii") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except (OSError, IndexError):  # (no /proc outside Linux: kill's answer stands)
        return True


def _context(modules: Sequence[str]) -> Any:
    """Where the workers come from. On Linux, from a single-threaded process (the command line's), forked from
    it once it has imported ``modules`` (the cases' own and the study's ``preload``): every worker starts with
    the simulator, the controllers and what they import lazily already loaded, at no CPU cost of its own.
    Otherwise (a process with threads, where a fork could copy a lock another thread holds; other platforms) a
    fork server that imports ``modules`` once, or spawned interpreters."""
    methods = mp.get_all_start_methods()
    if sys.platform == "linux" and "fork" in methods and threading.active_count() == 1:
        for m in modules:
            importlib.import_module(m)
        return mp.get_context("fork")
    if "forkserver" in methods:
        ctx = mp.get_context("forkserver")
        ctx.set_forkserver_preload(list(modules))
        return ctx
    return mp.get_context("spawn")


class WorkerDiedError(RuntimeError):
    """A worker process ended while it ran a case (killed, out of memory, a crash in compiled code)."""


def _in_processes(cases: Sequence[Case], ctx: Any, workers: int, bar: _Bar, times: dict[str, Timing]) -> dict[str, Any]:
    counter = ctx.Value("q", 0)
    started_q = ctx.SimpleQueue()
    finished: queue.Queue[tuple[str, bool, Any]] = queue.Queue()
    done: dict[str, Any] = {}
    started: set[str] = set()
    running: dict[str, int] = {}  # key -> pid of the worker that runs it
    rrd = recording_on()
    pool = ctx.Pool(workers, initializer=_worker_init, initargs=(counter, started_q))
    try:

        def start_ready() -> None:
            for c in cases:
                if c.key not in started and all(k in done for k in c.needs):
                    started.add(c.key)
                    pool.apply_async(
                        _in_worker,
                        (pickle.dumps((c, [done[k] for k in c.needs], rrd)),),
                        callback=lambda r, key=c.key: finished.put((key, True, r)),
                        error_callback=lambda e, key=c.key: finished.put((key, False, e)),
                    )

        start_ready()
        seen_ticks = 0
        while len(done) < len(cases):
            try:
                key, ok, result = finished.get(timeout=0.25)
            except queue.Empty:
                key = ""
            ticks = counter.value
            bar.ticks(ticks - seen_ticks)
            seen_ticks = ticks
            while not started_q.empty():
                k, pid = started_q.get()
                running[k] = pid
            if not key:
                for k, pid in running.items():
                    if k not in done and not _alive(pid):
                        raise WorkerDiedError(f"case {k!r}: its worker process (pid {pid}) died")
                continue
            if not ok:
                raise result
            done[key], times[key] = result
            running.pop(key, None)
            bar.case_done()
            start_ready()
    except KeyboardInterrupt:
        while not finished.empty():  # (cases that finished while this process looked elsewhere)
            key, ok, result = finished.get()
            if ok:
                done[key], times[key] = result
        pool.terminate()
        raise StudyInterrupted(done, len(cases)) from None
    except BaseException:
        pool.terminate()
        raise
    finally:
        pool.terminate()
        pool.join()
    return done


# --- on a Dask cluster -------------------------------------------------------------------------------------------
def run_remotely(case: Case, inputs: Sequence[Any], rrd: bool = True) -> tuple[Any, dict[str, bytes], str, Timing]:
    """On a cluster worker: run ``case`` in a temporary run directory (recorded only if ``rrd``, the study's
    setting, and the worker's ``$ITECH_ARM_RRD`` allows it); return its result, the directory's files (relative
    path -> bytes), the directory's path (the result may name files in it) and the timing."""
    tmp = Path(tempfile.mkdtemp(prefix="itech-arm-case-"))
    try:
        local = Case(case.key, case.fn, case.args, case.needs, tmp if case.out is not None else None)
        value, timing = _recorded_call(local, inputs, rrd)
        files = {str(p.relative_to(tmp)): p.read_bytes() for p in sorted(tmp.rglob("*")) if p.is_file()}
        return value, files, str(tmp), timing
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def result_of(shipped: tuple[Any, dict[str, bytes], str, Timing]) -> Any:
    """The result alone (what a dependent case takes; its files stay where they are)."""
    return shipped[0]


def relocated(value: Any, old: str, new: str) -> Any:
    """``value`` with every string that starts with the path ``old`` starting with ``new`` instead.

    >>> relocated({"files": ["/tmp/x/a.csv"], "n": 3}, "/tmp/x", "runs/s")
    {'files': ['runs/s/a.csv'], 'n': 3}
    """
    if isinstance(value, str):
        return new + value[len(old) :] if value.startswith(old) else value
    if isinstance(value, dict):
        return {k: relocated(v, old, new) for k, v in value.items()}
    if isinstance(value, list):
        return [relocated(v, old, new) for v in value]
    if type(value) is tuple:
        return tuple(relocated(v, old, new) for v in value)
    return value


def _on_cluster(cases: Sequence[Case], address: str, bar: _Bar, times: dict[str, Timing]) -> dict[str, Any]:
    try:
        dask: Any = importlib.import_module("distributed")
    except ImportError as exc:  # the optional extra
        raise RuntimeError("a cluster needs Dask distributed: pip install 'itech-arm[cluster]'") from exc
    try:
        client = dask.Client(address, timeout=10, set_as_default=False)
    except OSError as exc:
        raise ClusterUnreachableError(f"no Dask scheduler answers at {address} ({exc})") from None
    done: dict[str, Any] = {}
    futures: dict[str, Any] = {}
    values: dict[str, Any] = {}
    rrd = recording_on()
    try:
        for c in cases:
            ins = [values[k] for k in c.needs]
            futures[c.key] = client.submit(
                run_remotely, c, ins, rrd, key=f"{c.key}-{os.getpid()}-{time.time_ns()}", pure=False
            )
            values[c.key] = client.submit(result_of, futures[c.key], pure=False)
        keys = {f.key: k for k, f in futures.items()}
        for fut in dask.as_completed(list(futures.values()), loop=client.loop):
            key = keys[fut.key]
            value, files, remote_dir, times[key] = fut.result()
            case = next(c for c in cases if c.key == key)
            if case.out is not None:
                for rel, data in files.items():
                    with atomic_open(case.out / rel, "wb") as f:
                        f.write(data)
                value = relocated(value, remote_dir, str(case.out))
            done[key] = value
            bar.case_done()
    except KeyboardInterrupt:
        client.cancel(list(futures.values()) + list(values.values()))
        raise StudyInterrupted(done, len(cases)) from None
    except BaseException:
        client.cancel(list(futures.values()) + list(values.values()))
        raise
    finally:
        client.close()
    return done


# --- the one bar -------------------------------------------------------------------------------------------------
class _Bar:
    """The study's one progress bar: cases done, simulated seconds as they come (1 kHz ticks)."""

    def __init__(self, total: int, show: bool, label: str) -> None:
        self._bar: Any = None
        self._ticks = 0
        if show and total > 0:
            from tqdm import tqdm

            self._bar = tqdm(total=total, desc=label, unit="case", leave=False, mininterval=0.5)

    def __enter__(self) -> _Bar:
        return self

    def __exit__(self, *exc: object) -> None:
        if self._bar is not None:
            self._bar.close()

    def case_done(self) -> None:
        if self._bar is not None:
            self._bar.update(1)

    def ticks(self, n: int) -> None:
        self._ticks += n
        if self._bar is not None and n:
            self._bar.set_postfix_str(f"{self._ticks / 1000:.0f} s simulated", refresh=False)
