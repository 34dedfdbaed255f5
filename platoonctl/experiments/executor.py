"""Run experiment tasks on a local process pool or a Ray cluster, cached on disk by config.

A task is ``(fn, config)``: ``fn`` names a module-level function as ``"package.module:function"``
and ``config`` is a JSON-serialisable dict; the function returns a JSON-serialisable dict.
The task's identity is the SHA-256 of ``{"fn": fn, "config": config}`` (sorted keys), so a
task's result is a pure function of its config: seeds live in the config, never in the
scheduler, and the same tasks give the same results on 1 core, N processes or Ray.

Every finished task is written at once to ``CACHE/<key>.json`` (``platoonctl.atomic``, so
a file is complete or absent).  A rerun loads cached tasks and runs only the others; Ctrl-C
loses nothing already finished.  Side effects: the cache files, the worker processes, and a
Ray connection when asked for.
"""

from __future__ import annotations

import hashlib
import importlib
import json
import os
import tempfile
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from platoonctl import atomic

CACHE_FORMAT = 1
RAY_LOCAL = "local"
#: the signals that stop a command (docs/errors.md)
STOP_SIGNALS = frozenset({2, 15})  # SIGINT, SIGTERM (numbers: no signal import at load)


@dataclass(frozen=True)
class Task:
    """One unit of work: ``fn`` is ``"module:function"``, ``config`` a JSON-able dict."""

    fn: str
    config: dict[str, Any]

    def __post_init__(self) -> None:
        if ":" not in self.fn:
            raise ValueError(f"fn: expected 'module:function', got {self.fn!r}")
        try:
            canonical_json({"fn": self.fn, "config": self.config})
        except (TypeError, ValueError) as exc:
            raise ValueError(f"config: not JSON-serialisable ({exc})") from exc

    @property
    def key(self) -> str:
        blob = canonical_json({"fn": self.fn, "config": self.config}).encode()
        return hashlib.sha256(blob).hexdigest()[:24]


@dataclass(frozen=True)
class ExecOptions:
    """Where and how to run.  ``workers`` None = all cores; 1 = serial in this process."""

    workers: int | None = None
    ray_address: str | None = None  # None = local pool; "local" = start a local Ray; else address
    progress: bool = True
    desc: str = "tasks"

    def __post_init__(self) -> None:
        if self.workers is not None and self.workers < 1:
            raise ValueError(f"workers: must be >= 1, got {self.workers}")

    def n_workers(self) -> int:
        return self.workers if self.workers is not None else max(1, os.cpu_count() or 1)


@dataclass
class RunReport:
    """Results in task order, and what it took."""

    results: list[dict[str, Any]]
    n_cached: int
    n_computed: int
    wall_s: float
    task_s: list[float] = field(default_factory=list)  # compute time of each task (cached: as stored)


def canonical_json(obj: Any) -> str:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=True)


def resolve(fn: str) -> Callable[[dict[str, Any]], dict[str, Any]]:
    mod, _, name = fn.partition(":")
    try:
        return getattr(importlib.import_module(mod), name)
    except (ImportError, AttributeError) as exc:
        raise ValueError(f"fn: cannot import {fn!r} ({exc})") from exc


def execute(fn: str, config: dict[str, Any]) -> tuple[dict[str, Any], float]:
    """Run one task (in whatever process) -> (result, compute seconds)."""
    t0 = time.perf_counter()
    out = resolve(fn)(config)
    if not isinstance(out, dict):
        raise TypeError(f"{fn} returned {type(out).__name__}, expected dict")
    return out, time.perf_counter() - t0


def _worker_init() -> None:
    # Ctrl-C is the parent's business: it stops the pool and terminates the workers, so a
    # worker does not print its own KeyboardInterrupt traceback.  The worker was started with
    # SIGINT/SIGTERM blocked (``spawn_guard``): a Ctrl-C to the process group while it was
    # importing waited, and is dropped now; a SIGTERM ends it here (its parent stops too)
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, STOP_SIGNALS)
    # one BLAS / torch thread per worker: the pool already uses every core
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:
        pass


# --------------------------------------------------------------------------- cache


def cache_path(cache_dir: Path, task: Task) -> Path:
    return Path(cache_dir) / f"{task.key}.json"


def load_cached(cache_dir: Path, task: Task) -> tuple[dict[str, Any], float] | None:
    p = cache_path(cache_dir, task)
    try:
        rec = json.loads(p.read_text())
    except (FileNotFoundError, json.JSONDecodeError):
        return None
    if rec.get("format") != CACHE_FORMAT or rec.get("fn") != task.fn:
        return None
    return rec["result"], float(rec.get("elapsed_s", 0.0))


def store(cache_dir: Path, task: Task, result: dict[str, Any], elapsed: float) -> None:
    rec = {
        "format": CACHE_FORMAT,
        "fn": task.fn,
        "config": task.config,
        "elapsed_s": elapsed,
        "result": result,
    }
    atomic.write_text(cache_path(cache_dir, task), canonical_json(rec))


# --------------------------------------------------------------------------- runners


def run_tasks(
    tasks: Sequence[Task], cache_dir: Path | str | None, opts: ExecOptions | None = None
) -> RunReport:
    """Run ``tasks`` (cached ones are loaded, not run) and return their results in order.

    ``cache_dir`` None disables caching (every task runs).
    """
    opts = opts or ExecOptions()
    t0 = time.perf_counter()
    cdir = Path(cache_dir) if cache_dir is not None else None
    results: dict[str, tuple[dict[str, Any], float]] = {}
    pending: dict[str, Task] = {}
    for t in tasks:  # identical configs run once
        if t.key in results or t.key in pending:
            continue
        hit = load_cached(cdir, t) if cdir is not None else None
        if hit is not None:
            results[t.key] = hit
        else:
            pending[t.key] = t
    n_cached = len(results)

    from tqdm.auto import tqdm

    bar = tqdm(
        total=n_cached + len(pending), initial=n_cached, desc=opts.desc, unit="task",
        disable=not opts.progress, dynamic_ncols=True,
    )

    def done(task: Task, res: dict[str, Any], elapsed: float) -> None:
        # round-trip through the cache's JSON form: a fresh result is then exactly what a
        # rerun loads (key order, lists for tuples, floats), so outputs do not depend on caching
        res = json.loads(canonical_json(res))
        if cdir is not None:
            store(cdir, task, res, elapsed)
        results[task.key] = (res, elapsed)
        bar.update(1)

    try:
        todo = list(pending.values())
        if not todo:
            pass
        elif opts.ray_address is not None:
            _run_ray(todo, opts, done)
        elif opts.n_workers() == 1 or len(todo) == 1:
            from platoonctl.errors import raise_pending

            for t in todo:
                # a signal whose Interrupted was swallowed inside a task (raised in a __del__
                # or a gc callback) would let the serial loop run on to the end, exit 0
                raise_pending()
                res, el = execute(t.fn, t.config)
                done(t, res, el)
            raise_pending()
        else:
            _run_pool(todo, opts, done, f" in {cdir}/" if cdir is not None else "")
    finally:
        bar.close()
    keys = [t.key for t in tasks]
    return RunReport(
        [results[k][0] for k in keys], n_cached, len(pending), time.perf_counter() - t0,
        [results[k][1] for k in keys],
    )


#: how long stopped workers get to exit on SIGTERM before they are killed [s]
STOP_GRACE_S = 0.5
#: how often the scheduling loop looks for a deferred signal [s]
POLL_S = 0.1


def worker_signals() -> None:
    """Pool-worker initializer: SIGTERM raises Interrupted there too (a trainer checkpoints)."""
    import signal

    from platoonctl.errors import Interrupted

    def handler(signum: int, _frame: object) -> None:
        raise Interrupted(signum)

    signal.signal(signal.SIGTERM, handler)


@contextmanager
def stop_pool_on_interrupt(pool: object) -> Iterator[None]:
    """On SIGINT/SIGTERM in the parent: SIGTERM every worker (each flushes), cancel the rest,
    instead of waiting for the running tasks to finish."""
    try:
        yield
    except KeyboardInterrupt:
        for proc in list((getattr(pool, "_processes", None) or {}).values()):
            if proc.is_alive():
                proc.terminate()
        pool.shutdown(wait=True, cancel_futures=True)  # type: ignore[attr-defined]
        raise


@contextmanager
def deferred_signals() -> Iterator[list[int]]:
    """SIGINT/SIGTERM only noted while the pool / Ray loop waits; the loop raises Interrupted
    at a safe point (``raise_noted``).  Raised inside concurrent.futures' own locking, the
    exception can leave a future's lock held, and the pool's manager thread then blocks the
    interpreter's exit for ever (seen: a SIGTERM that never ended the command)."""
    import signal
    import threading

    noted: list[int] = []
    if threading.current_thread() is not threading.main_thread():
        yield noted
        return

    def note(signum: int, _frame: object) -> None:
        from platoonctl.errors import note_signal

        note_signal(signum)
        noted.append(signum)

    old = {sig: signal.signal(sig, note) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield noted
    finally:
        for sig, h in old.items():
            signal.signal(sig, h)
    # a signal noted after the loop's last look (while the last result was stored) would
    # otherwise be lost: the command would go on to its next phase, even start a new pool
    raise_noted(noted)


@contextmanager
def spawn_guard() -> Iterator[None]:
    """Block SIGINT/SIGTERM in this thread while it starts worker processes: a child inherits
    the mask through fork and exec, so a Ctrl-C to the process group cannot kill a worker
    that is still importing (before ``_worker_init`` ignores SIGINT): that broke the pool
    with a traceback.  Blocked, not ignored: a signal to this process waits and is handled
    (noted by ``deferred_signals``) as soon as the block ends; none is lost.  CPython starts
    its resource tracker the same way."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.pthread_sigmask(signal.SIG_BLOCK, STOP_SIGNALS)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def raise_noted(noted: list[int]) -> None:
    if noted:
        from platoonctl.errors import Interrupted

        raise Interrupted(noted[0])


def task_label(task: Task) -> str:
    """A task as a user can find it: its function, key and run directory when it has one."""
    where = task.config.get("run_dir")
    return (f"{task.fn.rpartition(':')[2]} task {task.key}"
            + (f" (run {Path(str(where)).name})" if where else ""))


def _execute_marked(fn: str, config: dict[str, Any], key: str,
                    marks: str) -> tuple[dict[str, Any], float]:
    """``execute`` in a pool worker, leaving ``marks/<pid>`` = the task key while it runs (so
    the parent can name the task of a worker that died)."""
    mark = Path(marks) / str(os.getpid())
    try:
        mark.write_text(key)
    except OSError:
        pass
    try:
        return execute(fn, config)
    finally:
        mark.unlink(missing_ok=True)


def stop_processes(procs: Sequence[Any], grace_s: float = STOP_GRACE_S) -> None:
    """SIGTERM every live process, SIGKILL those still alive after ``grace_s``, reap them all
    (a worker blocked on a full result pipe never reads a signal-free request to stop)."""
    live = [pr for pr in procs if pr.is_alive()]
    for pr in live:
        pr.terminate()
    deadline = time.monotonic() + grace_s
    for pr in live:
        pr.join(max(0.0, deadline - time.monotonic()))
    for pr in live:
        if pr.is_alive():
            pr.kill()
            pr.join(2.0)


def _died(procs: dict[int, Any], marks: Path, task_of: dict[str, Task], n_done: int,
          cache_note: str) -> str:
    """One line: which task's worker died, how, and what is kept."""
    import signal as _signal

    def failed() -> list[tuple[int, int]]:
        return [(pid, pr.exitcode) for pid, pr in procs.items()
                if pr.exitcode is not None and pr.exitcode != 0]

    dead = failed()
    for _ in range(20):  # the pool can notice a broken worker before its exit code is reaped
        if dead:
            break
        time.sleep(0.05)
        dead = failed()
    names = []
    for pid, code in dead:
        try:
            key = (marks / str(pid)).read_text().strip()
        except OSError:
            key = ""
        how = (f"killed by {_signal.Signals(-code).name}" if code < 0 and
               -code in _signal.Signals._value2member_map_ else f"exit code {code}")
        what = task_label(task_of[key]) if key in task_of else "a task (between two tasks)"
        names.append(f"{what}: its worker process {pid} was {how}")
    head = "; ".join(names) or "a worker process died unexpectedly"
    return (f"{head}; the experiment stopped (not retried), {n_done} finished task(s) are "
            f"kept{cache_note}: rerun to continue")


def _run_pool(
    todo: list[Task], opts: ExecOptions, done: Callable[[Task, dict[str, Any], float], None],
    cache_note: str = "",
) -> None:
    """Run on a spawn process pool.  SIGINT/SIGTERM in the parent stop every worker at once
    (SIGTERM, SIGKILL after STOP_GRACE_S): finished tasks are cached, running ones are lost.
    A worker that dies (e.g. SIGKILL, out of memory) fails the run with one line naming its
    task; the tasks finished before stay cached (no retry: a task that kills its worker would
    likely kill the next one too)."""
    import multiprocessing as mp
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
    from concurrent.futures.process import BrokenProcessPool

    from platoonctl.errors import PlatoonctlError, raise_pending

    raise_pending()  # a signal of an earlier phase: no pool is started after it
    # spawn: no fork of a process that may hold libsumo / torch / Ray threads
    ex = ProcessPoolExecutor(
        max_workers=min(opts.n_workers(), len(todo)), mp_context=mp.get_context("spawn"),
        initializer=_worker_init,
    )
    marks = Path(tempfile.mkdtemp(prefix="platoonctl-tasks-"))
    seen: dict[int, Any] = {}  # every worker process the pool ever had (pid -> Process)

    def note_procs() -> None:
        seen.update(getattr(ex, "_processes", None) or {})

    task_of = {t.key: t for t in todo}
    n_done = 0
    try:
        with deferred_signals() as noted:
            try:
                futs = {}
                for t in todo:  # thousands of tasks take seconds: a signal stops it too
                    raise_noted(noted)
                    with spawn_guard():  # submit() may start a worker
                        f = ex.submit(_execute_marked, t.fn, t.config, t.key, str(marks))
                    futs[f] = t
                note_procs()
                while futs:
                    raise_noted(noted)
                    finished, _ = wait(futs, timeout=POLL_S, return_when=FIRST_COMPLETED)
                    note_procs()
                    raise_noted(noted)
                    for f in finished:
                        t = futs.pop(f)
                        res, el = f.result()
                        done(t, res, el)
                        n_done += 1
            except BrokenProcessPool:
                raise_noted(noted)  # workers that a signal to the group ended: a stop
                line = _died(seen, marks, task_of, n_done, cache_note)  # before the stop
                raise PlatoonctlError(line) from None
    except BaseException:
        # stop now: running workers are killed (their results were not finished, so nothing
        # computed is lost), queued tasks cancelled; finished ones are already in the cache
        note_procs()
        stop_processes(list(seen.values()))
        manager = getattr(ex, "_executor_manager_thread", None)
        ex.shutdown(wait=False, cancel_futures=True)
        if manager is not None:
            # let the pool's manager thread finish (it closes its wake-up pipe) before the
            # interpreter exits: Python 3.11's exit hook writes to that pipe and, racing a
            # closing one, prints "Exception ignored ... Bad file descriptor" after our line
            manager.join(10.0)
            del manager
        raise
    finally:
        import shutil

        shutil.rmtree(marks, ignore_errors=True)
    ex.shutdown(wait=True)


def _run_ray(
    todo: list[Task], opts: ExecOptions, done: Callable[[Task, dict[str, Any], float], None]
) -> None:
    try:
        import ray
    except ImportError as exc:  # pragma: no cover - ray is an optional extra
        raise ValueError("ray: not installed (pip install 'platoonctl[ray]')") from exc

    started = False
    if not ray.is_initialized():
        _ray_connect(ray, opts)
        started = True
    refs: dict[Any, Task] = {}
    try:
        remote = ray.remote(num_cpus=1)(_ray_execute)
        refs = {remote.remote(t.fn, t.config): t for t in todo}
        with deferred_signals() as noted:  # a signal: cancel the tasks at once (below)
            while refs:
                raise_noted(noted)
                ready, _ = ray.wait(list(refs), num_returns=1, timeout=POLL_S)
                raise_noted(noted)
                for r in ready:
                    t = refs.pop(r)
                    res, el = ray.get(r)
                    done(t, res, el)
    except BaseException:
        for r in refs:
            ray.cancel(r, force=True)
        raise
    finally:
        if started:
            ray.shutdown()


def _ray_execute(fn: str, config: dict[str, Any]) -> tuple[dict[str, Any], float]:
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    return execute(fn, config)


#: how long a Ray address may take to answer before the run fails with one line [s]
RAY_CONNECT_TIMEOUT_S = 20.0


def _split_address(address: str) -> tuple[str, int] | None:
    """(host, port) of ``host:port`` or ``ray://host:port``; None for ``auto`` and the like."""
    a = address.removeprefix("ray://")
    host, sep, port = a.rpartition(":")
    if not sep or not port.isdigit():
        return None
    return host.strip("[]") or "127.0.0.1", int(port)


def probe_ray_address(address: str, timeout_s: float = 5.0) -> None:
    """Fail with a one-line ValueError unless something listens at the Ray address.

    ``ray.init`` retries an unreachable GCS address for many minutes and a ``ray://`` client
    raises a long traceback; a plain TCP connect answers in milliseconds (refused) or within
    ``timeout_s`` (filtered), so an unreachable address fails fast.
    """
    import socket

    hp = _split_address(address)
    if hp is None:
        return
    try:
        with socket.create_connection(hp, timeout=timeout_s):
            pass
    except OSError as exc:
        why = exc.strerror or type(exc).__name__
        raise ValueError(f"ray: cannot reach {address} ({why}); is the cluster running "
                         "(ray start --head) and the address right?") from None


@contextmanager
def _ray_logs_held() -> Iterator[list[bool]]:
    """Hold Ray's log records while connecting: shown once the connection works, dropped on
    the error path (the CLI's error is then its only line).  ray.init off the main thread
    also notes that it set no SIGTERM handler: harmless, always dropped."""
    import logging

    held: list[tuple[logging.Handler, logging.LogRecord]] = []

    class _Hold(logging.Filter):
        def __init__(self, handler: logging.Handler) -> None:
            super().__init__()
            self.handler = handler

        def filter(self, record: logging.LogRecord) -> bool:
            if "SIGTERM handler is not set" not in record.getMessage():
                held.append((self.handler, record))
            return False

    hooks: list[tuple[logging.Handler, logging.Filter]] = []
    for name in ("ray", "ray._private.worker", "ray.util.client", "ray._private"):
        for h in logging.getLogger(name).handlers:
            f = _Hold(h)
            h.addFilter(f)
            hooks.append((h, f))
    show = [False]  # the caller sets show[0] once the connection works
    try:
        yield show
    finally:
        for h, f in hooks:
            h.removeFilter(f)
        if show[0]:
            for h, record in held:
                h.handle(record)


def _init_with_timeout(ray: Any, address: str, timeout_s: float, **kw: Any) -> None:
    """ray.init in a daemon thread; a one-line ValueError if it fails or does not return."""
    import threading

    box: dict[str, BaseException] = {}

    def target() -> None:
        try:
            ray.init(address=address, **kw)
        except BaseException as exc:  # reported below as one line
            box["exc"] = exc

    with _ray_logs_held() as show:
        th = threading.Thread(target=target, name="ray-connect", daemon=True)
        th.start()
        th.join(timeout_s)
        show[0] = not th.is_alive() and "exc" not in box  # else: the held lines are dropped
    if th.is_alive():
        raise ValueError(f"ray: no answer from {address} within {timeout_s:g} s")
    if "exc" in box:
        msg = str(box["exc"]).strip().splitlines()
        raise ValueError(f"ray: cannot connect to {address} "
                         f"({type(box['exc']).__name__}: {msg[0] if msg else ''})") from None


def _ray_connect(ray: Any, opts: ExecOptions) -> None:
    import platoonctl

    pkg = str(Path(platoonctl.__file__).resolve().parent)
    if opts.ray_address == RAY_LOCAL:
        # a local instance: workers share this machine's filesystem, PYTHONPATH reaches them
        src = str(Path(pkg).parent)
        env = {"PYTHONPATH": os.pathsep.join(filter(None, [src, os.environ.get("PYTHONPATH")]))}
        with _ray_logs_held() as show:
            ray.init(
                num_cpus=opts.n_workers(), include_dashboard=False, log_to_driver=False,
                runtime_env={"env_vars": env},
            )
            show[0] = True
    else:
        # a cluster: ship this checkout of platoonctl to every worker (its deps must be installed)
        probe_ray_address(opts.ray_address)
        _init_with_timeout(ray, opts.ray_address, RAY_CONNECT_TIMEOUT_S, log_to_driver=False,
                           runtime_env={"py_modules": [pkg]})
