"""Multi-seed sweeps: every (method, seed) of an experiment is one run folder.

Layout of a sweep folder (default ``sweeps/<experiment>``)::

    sweep.json                 experiment, seeds, epochs, and the state of every run
    <method key>/seed<k>/      one run folder each (config.json, metrics.csv, checkpoint.pt, DONE)

Re-running the same command skips finished runs (a ``DONE`` marker and one metrics row
per epoch), resumes unfinished ones from their checkpoints, and retries a failing run up
to ``retries`` more times, each retry resuming too. A run that still fails is reported
(and recorded in ``sweep.json``) and the command exits non-zero; nothing is dropped
silently. A run folder whose config differs from the sweep's is refused, never replaced.

Backends: ``ray`` (default) runs each run as one Ray task, on this machine
(``ray.init()``, at most ``jobs`` runs at once) or on an existing cluster
(``address``; the sweep folder must then be on storage every node sees);
``local`` runs each run in a worker process of its own, at most ``jobs`` at once, and needs
no Ray.

A worker lost mid-run (its process killed, out of memory, its Ray worker gone) fails only its
own run: the driver books it as a failed attempt ("worker lost"), and the retry resumes it from
its checkpoint; the rows written past that checkpoint are dropped and recomputed, so no epoch
appears twice. Every start, end, failure and retry is a line of ``sweep.log`` in the sweep
folder (and of the terminal).
"""

from __future__ import annotations

import dataclasses
import json
import multiprocessing
import os
import pathlib
import socket
import threading
import time
import traceback
from typing import Any, Protocol

from tqdm import tqdm

from grimgep.suite import experiments
from grimgep.training import config as config_mod
from grimgep.training import runs

MANIFEST = "sweep.json"
#: The sweep's event log: one timestamped line per run start, end, failure and retry.
SWEEP_LOG = "sweep.log"


@dataclasses.dataclass
class RunSpec:
    """One run of a sweep."""

    method: experiments.Method
    seed: int
    cfg: config_mod.TrainConfig
    path: pathlib.Path

    @property
    def name(self) -> str:
        return f"{self.method.key}/seed{self.seed}"


def run_state(spec: RunSpec) -> str:
    """``done``, ``partial`` (a folder to resume) or ``new``."""
    if (spec.path / runs.DONE).exists() and runs.has_log(spec.path / runs.METRICS):
        rows = runs.read_metrics(spec.path / runs.METRICS)
        if len(rows) >= spec.cfg.epochs:
            return "done"
    return "new" if runs.is_empty_run_dir(spec.path) else "partial"


#: Config fields a resumed sweep may change: they change what is logged, not what is trained.
LOGGING_ONLY = ("tensorboard", "tb_videos")


def check_config(spec: RunSpec) -> None:
    """Refuse a run folder that holds another configuration."""
    path = spec.path / runs.CONFIG
    if not path.exists():
        return
    diff = sorted(k for k in config_mod.differences(config_mod.load(path), spec.cfg) if k not in LOGGING_ONLY)
    if diff:
        raise ValueError(
            f"run folder {spec.path} holds a different config (fields {diff}); "
            "use another --out folder, or the same --seeds/--epochs as before"
        )


#: Seconds a worker waits for a run folder's lock (held by a worker of a killed sweep that is exiting).
LOCK_WAIT = 15.0
SWEEP_LOCK = "sweep.lock"


def _alive(pid: int) -> bool:
    """Whether process ``pid`` runs (a zombie, dead but not reaped, counts as gone)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except FileNotFoundError:
        return False
    except OSError:  # no /proc: ask the kernel
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return False
        except PermissionError:
            return True
        return True


_watching: list[int] = []


def exit_with_driver(driver: tuple[str, int], period: float = 0.5) -> None:
    """End this worker process as soon as the sweep's driver (``(hostname, pid)``) is gone, so that a
    killed sweep leaves no run training on: a daemon thread polls the driver, once per process."""
    host, pid = driver
    if host != socket.gethostname() or pid in _watching:  # a driver on another node: Ray ends its tasks
        return
    _watching.append(pid)

    def watch() -> None:
        while _alive(pid):
            time.sleep(period)
        os._exit(70)  # like SIGKILL: the run resumes from its last checkpoint

    threading.Thread(target=watch, name="grimgep-driver-watch", daemon=True).start()


@dataclasses.dataclass(frozen=True)
class WorkerResult:
    """What a sweep worker sends back for one run (pickled through a pipe or by Ray): finished
    (``epochs``, ``wall_time``, ``last_test``), or not run because another process holds the folder
    (``locked``), or failed (``error``: the traceback, or why the worker was lost)."""

    epochs: int = 0
    wall_time: float = 0.0
    last_test: dict[str, float] = dataclasses.field(default_factory=dict)
    locked: str | None = None
    error: str | None = None


def train_one(cfg_dict: dict, run_dir: str, driver: tuple[str, int] | None = None) -> WorkerResult:
    """Worker entry point (a Ray task or a pool process): train or resume one run."""
    from grimgep.perf import tune_malloc
    from grimgep.training.lifecycle import train

    tune_malloc()  # this worker process is the entry point: keep the per-step tensor buffers resident
    if driver is not None:
        exit_with_driver(driver)
    cfg = config_mod.from_dict(cfg_dict)
    path = pathlib.Path(run_dir)
    try:
        result = train(cfg, path, resume=not runs.is_empty_run_dir(path), progress=False, lock_wait=LOCK_WAIT)
    except runs.RunLockedError as e:
        return WorkerResult(locked=str(e))
    return WorkerResult(result.epochs_done, result.wall_time, dict(result.last_test))


def _safe_train_one(cfg_dict: dict, run_dir: str, driver: tuple[str, int] | None = None) -> WorkerResult:
    """``train_one`` returning the traceback as its ``error`` instead of raising (the local backend)."""
    try:
        return train_one(cfg_dict, run_dir, driver)
    except Exception:  # reported and retried by the driver
        return WorkerResult(error=traceback.format_exc())


def _worker_main(cfg_dict: dict, run_dir: str, driver: tuple[str, int], conn) -> None:
    """A local worker process: one run, its result sent back through ``conn``."""
    res = _safe_train_one(cfg_dict, run_dir, driver)
    conn.send(res)
    conn.close()


def lost_worker_error(pid: int, exitcode: int | None) -> str:
    """The error of a run whose worker process ended without a result."""
    import signal

    if exitcode is not None and exitcode < 0:
        try:
            how = f"killed by {signal.Signals(-exitcode).name}"
        except ValueError:
            how = f"killed by signal {-exitcode}"
    else:
        how = f"exit code {exitcode}"
    return f"WorkerLost: the worker process (pid {pid}) ended without a result ({how})"


class SweepLog:
    """``sweep.log``: appended, one line per event, each also shown above the progress bar."""

    def __init__(self, path: pathlib.Path):
        self.path = path

    def __call__(self, text: str) -> None:
        stamp = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
        with self.path.open("a") as f:
            f.write(f"{stamp} {text}\n")
        tqdm.write(text)


class SweepBar:
    """The sweep's progress bar: epochs written over all runs, and how many runs are done.

    Redrawn only when something changed (not on every poll: logs stay short). When resumed
    runs drop rows written past their checkpoints, the count falls: the bar then starts over
    from the new count, so its rate is never negative.
    """

    def __init__(self, desc: str, total: int, epochs: int, runs: int, done: int, enabled: bool, file=None):
        self._args = dict(total=total, desc=desc, unit="ep", disable=not enabled, file=file)
        self.runs = runs
        self._bar = tqdm(initial=epochs, **self._args)
        self._bar.set_postfix(runs=f"{done}/{runs} done")
        self._shown = (epochs, done, 0)

    def show(self, epochs: int, done: int, failed: int) -> None:
        state = (epochs, done, failed)
        if state == self._shown:
            return
        self._shown = state
        if epochs < self._bar.n:  # a fresh bar: tqdm's reset() would draw once with a negative rate
            self._bar.close()
            self._bar = tqdm(initial=epochs, **self._args)
        self._bar.n = epochs
        self._bar.set_postfix(runs=f"{done}/{self.runs} done" + (f", {failed} failed" if failed else ""), refresh=False)
        self._bar.refresh()

    def close(self) -> None:
        self._bar.close()


def _run_local(todo: list[RunSpec], jobs: int, driver, log: SweepLog, book, refresh) -> None:
    """Each run in a spawned process of its own, at most ``jobs`` at once. A process that ends
    without sending a result (killed) fails its run alone; ``book`` says whether to retry it."""
    from multiprocessing.connection import wait

    ctx = multiprocessing.get_context("spawn")
    queue = list(todo)
    running: dict[Any, tuple[RunSpec, Any, Any]] = {}  # process sentinel -> (spec, process, connection)
    try:
        while queue or running:
            while queue and len(running) < jobs:
                spec = queue.pop(0)
                recv, send = ctx.Pipe(duplex=False)
                proc = ctx.Process(
                    target=_worker_main, args=(config_mod.to_dict(spec.cfg), str(spec.path), driver, send)
                )
                proc.start()
                send.close()  # the child holds the only writing end: EOF once it is gone
                running[proc.sentinel] = (spec, proc, recv)
                log(f"run {spec.name} started (worker pid {proc.pid})")
            ready = wait(list(running) + [c for _, _, c in running.values()], timeout=2.0)
            for sentinel in [k for k, (_, proc, conn) in running.items() if k in ready or conn in ready]:
                spec, proc, conn = running[sentinel]
                res = None
                try:
                    if conn.poll():
                        res = conn.recv()
                except (EOFError, OSError):
                    res = None
                if res is None and proc.is_alive():
                    continue  # EOF not yet; the process is ending
                proc.join()
                conn.close()
                del running[sentinel]
                if res is None:
                    res = WorkerResult(error=lost_worker_error(proc.pid, proc.exitcode))
                if book(spec, res):
                    queue.insert(0, spec)
            refresh()
    finally:  # an interrupted driver: its workers end too (they resume from their checkpoints)
        for _, proc, _conn in running.values():
            proc.terminate()
        for _, proc, conn in running.values():
            proc.join(10)
            conn.close()


@dataclasses.dataclass
class SweepResult:
    done: list[str]
    failed: dict[str, str]  # run name -> last error
    skipped: list[str]  # already finished before this call
    wall_time: float
    locked: dict[str, str] = dataclasses.field(default_factory=dict)  # run name -> who holds it (not run)


class _Manifest:
    def __init__(self, out: pathlib.Path, exp: experiments.Experiment, seeds: int, epochs: int | None):
        self.path = out / MANIFEST
        self.data: dict[str, Any] = {"experiment": exp.name, "seeds": seeds, "epochs": epochs, "runs": {}}
        if self.path.exists():
            old = json.loads(self.path.read_text())
            if old.get("experiment") != exp.name:
                raise ValueError(
                    f"{out} holds the sweep of experiment {old.get('experiment')!r}, not {exp.name!r}; "
                    "choose another --out folder"
                )
            self.data["runs"] = old.get("runs", {})

    def set(self, name: str, write: bool = True, **fields: Any) -> None:
        self.data["runs"].setdefault(name, {}).update(fields)
        if write:
            self.write()

    def write(self) -> None:
        tmp = self.path.with_suffix(".tmp")
        tmp.write_text(json.dumps(self.data, indent=1) + "\n")
        os.replace(tmp, self.path)


def plan(
    exp: experiments.Experiment,
    out: pathlib.Path,
    seeds: int | None = None,
    epochs: int | None = None,
    imports: tuple[str, ...] = (),
    tensorboard: bool = False,
    methods: tuple[str, ...] = (),
    tb_videos: int = 0,
) -> list[RunSpec]:
    """Every run of ``exp``; ``imports`` are added to each run's ``--imports`` (its worker imports them);
    ``tensorboard``: every run also writes TensorBoard events into its ``tb/``, with ``tb_videos``
    test episodes as videos at each evaluation."""
    specs = []
    for m, s, cfg in exp.runs(seeds, epochs, methods):
        if imports:
            cfg = dataclasses.replace(cfg, imports=tuple(dict.fromkeys(cfg.imports + tuple(imports))))
        if tensorboard:
            cfg = dataclasses.replace(cfg, tensorboard=True, tb_videos=tb_videos)
        elif tb_videos:
            raise ValueError(f"--tb-videos {tb_videos} writes videos into TensorBoard's events: add --tensorboard")
        specs.append(RunSpec(m, s, cfg, out / m.key / f"seed{s}"))
    return specs


def _cpus_per_run(spec: RunSpec) -> int:
    return max(1, spec.cfg.torch_threads)


def _count_epochs(specs: list[RunSpec]) -> int:
    total = 0
    for s in specs:
        p = s.path / runs.METRICS
        if runs.has_log(p):
            total += max(0, len(runs.read_text(p).splitlines()) - 1)
    return total


def run_sweep(
    exp: experiments.Experiment,
    out: pathlib.Path,
    *,
    seeds: int | None = None,
    epochs: int | None = None,
    backend: str = "ray",
    address: str | None = None,
    jobs: int = 0,
    retries: int = 2,
    progress: bool = True,
    imports: tuple[str, ...] = (),
    tensorboard: bool = False,
    methods: tuple[str, ...] = (),
    tb_videos: int = 0,
) -> SweepResult:
    """Run (or continue) every run of ``exp`` under ``out``; see the module docstring. ``imports``:
    modules every run imports first (where its samplers and envs are registered); ``tensorboard``:
    every run also writes TensorBoard events (``tensorboard --logdir out`` shows them all), with
    ``tb_videos`` test episodes as videos; ``methods``: only the methods of these folder keys."""
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {sorted(BACKENDS)}, got {backend!r}")
    if retries < 0:
        raise ValueError(f"--retries must be >= 0, got {retries}")
    out = pathlib.Path(out)
    specs = plan(exp, out, seeds, epochs, imports, tensorboard, methods, tb_videos)
    from grimgep.training.lifecycle import check_runnable

    for spec in specs:
        check_config(spec)
        check_runnable(spec.cfg)
    if out.exists() and not out.is_dir():
        raise runs.RunExistsError(f"--out {out} is a file, not a folder; choose another --out")
    if out.exists() and any(out.iterdir()) and not (out / MANIFEST).exists():
        raise runs.RunExistsError(
            f"{out} exists and holds no {MANIFEST}: it is not a sweep folder; choose another --out"
        )
    out.mkdir(parents=True, exist_ok=True)
    with runs.RunLock(out, name=SWEEP_LOCK):  # one driver per sweep folder
        return _run_sweep(exp, out, specs, seeds, epochs, backend, address, jobs, retries, progress)


class _Ledger:
    """The results of one sweep call: attempts, what is done, failed or held by another process, each
    booked in the manifest and the sweep's log as it arrives."""

    def __init__(self, manifest: _Manifest, log: SweepLog, todo: list[RunSpec], skipped: list[str], retries: int):
        self.manifest, self.log, self.retries = manifest, log, retries
        self.attempts = {s.name: 0 for s in todo}
        self.done: list[str] = list(skipped)
        self.failed: dict[str, str] = {}
        self.locked: dict[str, str] = {}

    def book(self, spec: RunSpec, res: WorkerResult) -> bool:
        """Book a worker's result; True when the run needs another attempt."""
        name = spec.name
        self.attempts[name] += 1
        if res.locked is not None:  # another process trains it: not ours to run, not a failure
            self.manifest.set(name, status="locked", error=res.locked)
            self.log(f"run {name} skipped: {res.locked}")
            self.locked[name] = res.locked
            return False
        if res.error is not None:
            err = res.error.strip().splitlines()[-1] if res.error.strip() else "unknown error"
            again = self.attempts[name] <= self.retries
            self.manifest.set(
                name, status="retrying" if again else "failed", attempts=self.attempts[name], error=res.error[-4000:]
            )
            self.log(
                f"run {name} failed (attempt {self.attempts[name]}): {err}"
                + ("; retrying from its checkpoint" if again else "; giving up")
            )
            if not again:
                self.failed[name] = err
            return again
        self.manifest.set(
            name,
            status="done",
            attempts=self.attempts[name],
            wall_time=res.wall_time,
            last_test=res.last_test,
            error=None,
        )
        self.done.append(name)
        self.log(f"run {name} done (attempt {self.attempts[name]}, {res.epochs} epochs)")
        return False


class Backend(Protocol):
    """Where a sweep's runs train. ``run`` trains ``todo``, at most ``jobs`` at once, hands every
    :class:`WorkerResult` (a lost worker's: its ``error``) to ``book``, which says
    whether to try the run again, and calls ``refresh`` (the progress bar) now and then."""

    def run(self, todo: list[RunSpec], jobs: int, driver, log: SweepLog, book, refresh) -> None: ...


class LocalBackend:
    """Each run in a spawned worker process of its own (no Ray)."""

    def run(self, todo: list[RunSpec], jobs: int, driver, log: SweepLog, book, refresh) -> None:
        _run_local(todo, min(jobs, len(todo)), driver, log, book, refresh)


@dataclasses.dataclass
class RayBackend:
    """Each run one Ray task: on a Ray instance started here (``address`` None), or on a cluster."""

    address: str | None = None

    def start(self, jobs: int, todo: list[RunSpec]):
        from grimgep.extras import require

        ray = require("ray", "sweep")
        os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
        if ray.is_initialized():
            return ray
        if self.address:
            ray.init(address=self.address, log_to_driver=False)
            return ray
        ray.init(num_cpus=jobs * max(_cpus_per_run(s) for s in todo), include_dashboard=False, log_to_driver=False)
        # should this driver be killed, Ray's daemons go with it (its tasks watch the driver too)
        import subprocess
        import sys

        subprocess.Popen(
            [sys.executable, str(pathlib.Path(__file__).with_name("reaper.py")), str(os.getpid())],
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            start_new_session=True,
        )
        return ray

    def run(self, todo: list[RunSpec], jobs: int, driver, log: SweepLog, book, refresh) -> None:
        ray = self.start(jobs, todo)
        remote = ray.remote(max_retries=0)(train_one)

        def submit(spec: RunSpec):
            return remote.options(num_cpus=_cpus_per_run(spec)).remote(
                config_mod.to_dict(spec.cfg), str(spec.path), driver
            )

        try:
            pending = {submit(s): s for s in todo}
            for s in todo:
                log(f"run {s.name} submitted")
            while pending:
                ready, _ = ray.wait(list(pending), num_returns=1, timeout=2.0)
                for ref in ready:
                    spec = pending.pop(ref)
                    try:
                        res = ray.get(ref)
                    except Exception as e:  # the task raised, or its worker died
                        res = WorkerResult(error=f"{type(e).__name__}: {e}")
                    if book(spec, res):
                        pending[submit(spec)] = spec
                        log(f"run {spec.name} submitted again")
                refresh()
        finally:  # also on Ctrl-C: the local Ray instance goes down with the driver
            if not self.address:
                ray.shutdown()


#: The sweep backends by ``--backend`` name.
BACKENDS: dict[str, Any] = {"local": lambda address: LocalBackend(), "ray": RayBackend}


def _run_sweep(exp, out, specs, seeds, epochs, backend, address, jobs, retries, progress) -> SweepResult:
    manifest = _Manifest(out, exp, seeds or exp.seeds, epochs)
    finished_before = {s.name for s in specs if run_state(s) == "done"}
    skipped = [s.name for s in specs if s.name in finished_before]
    todo = [s for s in specs if s.name not in finished_before]
    for s in specs:
        status = "done" if s.name in finished_before else manifest.data["runs"].get(s.name, {}).get("status", "pending")
        manifest.set(
            s.name, write=False, method=s.method.label, seed=s.seed, dir=str(s.path.relative_to(out)), status=status
        )
    manifest.write()
    if jobs <= 0:
        jobs = max(1, (os.cpu_count() or 1) // max([_cpus_per_run(s) for s in specs] or [1]))
    start = time.perf_counter()
    bar = SweepBar(
        f"{exp.name} epochs", sum(s.cfg.epochs for s in specs), _count_epochs(specs), len(specs), len(skipped), progress
    )
    log = SweepLog(out / SWEEP_LOG)
    log(
        f"sweep {exp.name}: {len(todo)} of {len(specs)} runs to train ({len(skipped)} done before), "
        f"backend {backend}, {jobs} at once, driver pid {os.getpid()}"
    )
    ledger = _Ledger(manifest, log, todo, skipped, retries)

    def refresh() -> None:
        bar.show(_count_epochs(specs), len(ledger.done), len(ledger.failed))

    if todo:
        driver = (socket.gethostname(), os.getpid())
        BACKENDS[backend](address).run(todo, jobs, driver, log, ledger.book, refresh)
    refresh()
    bar.close()
    return SweepResult(ledger.done, ledger.failed, skipped, time.perf_counter() - start, ledger.locked)
