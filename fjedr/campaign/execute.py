"""Running a study on dask.distributed: chunks of jobs as tasks, every finished run stored at once.

:func:`run_campaign` computes the (sample, controller) jobs of a study that its
results store does not hold yet, on a ``LocalCluster`` it starts (worker
processes, one thread each, dask's scratch space in a private folder inside the
output folder) or on an existing scheduler (``scheduler=ADDRESS``, or dask's own
``scheduler-address`` configuration).  A task lost with its worker is retried by
dask on another worker; if dask gives up, its jobs are stored as ``lost`` and the
next run computes them.  Ctrl-C cancels what is running, keeps every stored row
and says how to resume.
"""
from __future__ import annotations

import contextlib
import dataclasses
import logging
import math
import shutil
import sys
import tempfile
import time
from pathlib import Path

from .study import Study
from .runs import run_chunk
from .store import ResultStore
from ..core.params import ParamError
from ..core.resources import PACKAGE_DIR, without_other_copies

__all__ = ["run_campaign", "run_local", "ClusterError", "SCHEDULER_TIMEOUT", "CampaignOutcome", "plan_chunks", "resolve_engine", "STORE_NAME",
           "campaign_client", "Progress"]

STORE_NAME = "results.sqlite"


@dataclasses.dataclass
class CampaignOutcome:
    """What :func:`run_campaign` did: total jobs, stored before, computed now, the rows, interrupted or not."""

    out: Path
    total: int
    stored_before: int
    computed: int
    rows: list
    interrupted: bool = False


def resolve_engine(study: Study, engine: str | None = None) -> str:
    """``auto`` -> ``batch`` for the models the batched engine handles (single link), else ``perrun``;
    ``fmu`` needs the study's FMUs (else a ParamError)."""
    engine = engine or study.engine
    if engine == "fmu" and not (study.plant_fmu and study.controller_fmu):
        raise ParamError(study.source, "plant.fmu", study.plant_fmu, "the fmu engine needs plant.fmu and "
                         "plant.controller_fmu in the study (FMUs built by fjedr build-fmu)")
    if engine == "auto":
        return "batch" if study.plant_table["rigid"]["kind"] == "single_link" else "perrun"
    return engine


CHUNKED_ENGINES = ("batch", "native")
"""Engines whose tasks hold up to ``batch_size`` jobs: the batched engine integrates them together; a native
run takes milliseconds, less than dask's cost of one task."""


def plan_chunks(jobs: list, engine: str, batch_size: int) -> list[list]:
    """Tasks: one job each (the other per-run engines) or up to ``batch_size`` jobs of one controller
    (:data:`CHUNKED_ENGINES`)."""
    if engine not in CHUNKED_ENGINES:
        return [[j] for j in jobs]
    by_ctrl: dict[str, list] = {}
    for job in jobs:
        by_ctrl.setdefault(job[1], []).append(job)
    return [js[i:i + batch_size] for js in by_ctrl.values() for i in range(0, len(js), batch_size)]


class Progress:
    """One line on stderr: bar, runs done/total, rate, time left, counts per status."""

    def __init__(self, total: int, done: int, enabled: bool):
        self.total, self.done, self.enabled = total, done, enabled
        self.start_done, self.t0, self._last = done, time.perf_counter(), 0.0
        self.counts: dict[str, int] = {}

    def update(self, records: list[dict]) -> None:
        self.done += len(records)
        for r in records:
            self.counts[r["status"]] = self.counts.get(r["status"], 0) + 1
        now = time.perf_counter()
        if self.enabled and (now - self._last > 0.25 or self.done == self.total):
            self._last = now
            sys.stderr.write("\r" + self.line(now))
            sys.stderr.flush()

    def line(self, now: float) -> str:
        new, dt = self.done - self.start_done, max(now - self.t0, 1e-9)
        rate = new / dt
        left = (self.total - self.done) / rate if rate > 0 else math.inf
        width = 24
        fill = int(width * self.done / self.total) if self.total else width
        eta = f"{int(left // 60)}:{int(left % 60):02d}" if math.isfinite(left) else "?"
        counts = ", ".join(f"{k} {v}" for k, v in sorted(self.counts.items()))
        return f"[{'#' * fill}{'.' * (width - fill)}] {self.done}/{self.total} runs  {rate:.2f} runs/s  " \
               f"left {eta}  ({counts})   "

    def close(self) -> None:
        if self.enabled:
            sys.stderr.write("\n")
            sys.stderr.flush()


SCHEDULER_TIMEOUT = 10.0
"""Seconds a campaign waits for the dask scheduler given by ``--scheduler`` (or dask's configuration)."""


class ClusterError(RuntimeError):
    """The dask scheduler cannot be reached, or the LocalCluster did not start: nothing was run (exit 1)."""


def _first_line(exc: BaseException) -> str:
    """The innermost reason of a chain of exceptions, on one line."""
    while exc.__cause__ is not None or (exc.__context__ is not None and not exc.__suppress_context__):
        exc = exc.__cause__ or exc.__context__
    text = " ".join(str(exc).split()) or type(exc).__name__
    return f"{type(exc).__name__}: {text}"[:300]


@contextlib.contextmanager
def _workers_import_this_fjedr():
    """While the block starts worker processes, ``sys.path`` holds no other copy of fjedr.

    Spawned dask workers inherit ``sys.path``: with the copy of fjedr that an FMU instantiated here put
    first (:func:`fjedr.core.resources.without_other_copies`) they would unpickle the campaign's tasks
    with it (it has no ``fmu_src/`` and is deleted with the FMU), every task would fail to deserialize
    and the campaign would wait for ever.
    """
    before = list(sys.path)
    sys.path[:] = without_other_copies(before, "fjedr", PACKAGE_DIR)
    try:
        yield
    finally:
        sys.path[:] = before


def campaign_client(scheduler: str | None, workers: int, scratch_parent: Path):
    """(client, cluster or None, private scratch folder or None); :class:`ClusterError` if there is none."""
    import dask
    from dask.distributed import Client, LocalCluster

    address = scheduler or dask.config.get("scheduler-address", None)
    if address:
        print(f"campaign: connecting to the dask scheduler at {address} (giving up after {SCHEDULER_TIMEOUT:g} s)",
              file=sys.stderr, flush=True)
        try:
            return Client(address, timeout=f"{SCHEDULER_TIMEOUT}s"), None, None
        except (OSError, TimeoutError, ValueError) as exc:
            raise ClusterError(f"no dask scheduler answered at {address} within {SCHEDULER_TIMEOUT:g} s "
                               f"({_first_line(exc)}); nothing was run") from None
    scratch = Path(tempfile.mkdtemp(prefix=".dask-scratch-", dir=scratch_parent))
    cluster = None
    try:
        # no dashboard; the scheduler's HTTP endpoint on a free port rather than a shared fixed one
        # a run's failure is stored with its reason; what the workers log (e.g. a heartbeat lost while the
        # cluster shuts down) is kept to critical messages
        with _workers_import_this_fjedr():
            cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None,
                                   scheduler_kwargs={"dashboard_address": ":0"}, local_directory=str(scratch),
                                   silence_logs=logging.CRITICAL)
        return Client(cluster), cluster, scratch
    except Exception as exc:  # noqa: BLE001 - whatever stopped a worker or the scheduler from starting
        if cluster is not None:
            with contextlib.suppress(Exception):
                cluster.close()
        shutil.rmtree(scratch, ignore_errors=True)
        raise ClusterError(f"the LocalCluster of {workers} worker process(es) did not start ({_first_line(exc)}); "
                           "nothing was run: run the same command again") from None


@contextlib.contextmanager
def cluster_client(scheduler: str | None, workers: int, scratch_parent: Path, client=None):
    """A dask client for the duration of the block: ``client`` as given, or one of :func:`campaign_client` torn down after."""
    if client is not None:
        yield client
        return
    client, cluster, scratch = campaign_client(scheduler, workers, scratch_parent)
    try:
        yield client
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
        if scratch is not None:
            shutil.rmtree(scratch, ignore_errors=True)


def _lost(job, exc: BaseException) -> dict:
    sample, label = job
    return {"sample": sample.id, "sample_name": sample.name, "controller": label, "sampled": sample.values,
            "status": "lost", "reason": f"task lost: {type(exc).__name__}: {exc}", "engine": None}


def run_local(study: Study, engine: str | None = None) -> list[dict]:
    """Every run of ``study`` in this process, no dask and no store: one record per sample x controller.

    For small studies and tests; the records are those a campaign stores (same engines).
    """
    engine = resolve_engine(study, engine)
    jobs = [(s, label) for s in study.samples() for label, _ in study.controllers]
    return run_chunk(study, jobs, engine)


def run_campaign(study: Study, out: str | Path, *, scheduler: str | None = None, workers: int = 2,
                 engine: str | None = None, batch_size: int = 64, progress: bool = True,
                 client=None) -> CampaignOutcome:
    """Compute every missing (sample, controller) row of ``study`` into ``out/results.sqlite``.

    Parameters
    ----------
    study : Study
    out : path
        Output folder (created); the results store lives there, so the same call resumes.
    scheduler : str, optional
        Address of a running dask scheduler; default: dask's configuration, else a LocalCluster.
    workers : int
        Worker processes of the LocalCluster.
    engine : {"auto", "batch", "perrun", "native", "fmu"}, optional
        Default: the study's ``run.engine``.
    batch_size : int
        Jobs per task for the batched and the native engine.
    client : dask.distributed.Client, optional
        Use this client (and its cluster) as it is.
    """
    engine = resolve_engine(study, engine)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    store = ResultStore(out / STORE_NAME, study.fingerprint(), study.name)
    try:
        labels = [label for label, _ in study.controllers]
        jobs = [(s, label) for s in study.samples() for label in labels]
        done = store.done()
        pending = [j for j in jobs if (j[0].id, j[1]) not in done]
        stored_before = len(jobs) - len(pending)
        print(f"campaign {study.name}: {len(jobs)} runs ({len(jobs) // max(len(labels), 1)} samples x "
              f"{len(labels)} controllers), {stored_before} already stored in {store.path}, computing "
              f"{len(pending)} with the {engine} engine", flush=True)
        computed, interrupted = 0, False
        if pending:
            computed, interrupted = _compute(study, pending, engine, batch_size, store, len(jobs), stored_before,
                                             scheduler, workers, out, progress, client)
        if interrupted:
            print(f"interrupted: {stored_before + computed} of {len(jobs)} runs are stored in {store.path}; "
                  "run the same command again to compute the rest", file=sys.stderr, flush=True)
        return CampaignOutcome(out, len(jobs), stored_before, computed, store.rows(), interrupted)
    finally:
        store.close()


class _Interrupt:
    """SIGINT sets a flag that the collecting loop polls (in the main thread only).

    A KeyboardInterrupt can be raised anywhere, also inside a finaliser, where Python
    swallows it (dask's ``Future.__del__``): the campaign would then go on as if no
    Ctrl-C had come.  The flag cannot be lost.
    """

    def __init__(self):
        self.set = False
        self._previous = None

    def __enter__(self):
        import signal
        import threading

        if threading.current_thread() is threading.main_thread():
            self._previous = signal.signal(signal.SIGINT, self._handle)
        return self

    def _handle(self, signum, frame):
        self.set = True

    def __exit__(self, *exc):
        import signal

        if self._previous is not None:
            signal.signal(signal.SIGINT, self._previous)
        return False


def _compute(study, pending, engine, batch_size, store, total, stored_before, scheduler, workers, out, progress,
             client):
    from dask.distributed import as_completed

    bar = Progress(total, stored_before, progress)
    futures = {}
    computed = 0
    try:
        with cluster_client(scheduler, workers, out, client) as client, _Interrupt() as interrupt:
            try:
                chunks = plan_chunks(pending, engine, batch_size)
                futures = {client.submit(run_chunk, study, chunk, engine, pure=False): chunk for chunk in chunks}
                ac = as_completed(list(futures))
                while not ac.is_empty():
                    if interrupt.set:
                        raise KeyboardInterrupt
                    ready = ac.next_batch(block=False)
                    if not ready:
                        time.sleep(0.05)
                        continue
                    for fut in ready:
                        chunk = futures.pop(fut)
                        try:
                            records = fut.result()
                        except Exception as exc:  # the task itself was lost (its worker died too often, cancelled)
                            records = [_lost(job, exc) for job in chunk]
                        for r in records:
                            computed += store.add(r) and r["status"] != "lost"
                        bar.update(records)
                return computed, False
            except KeyboardInterrupt:
                _quiet_dask()
                client.cancel(list(futures))  # a cluster that is not ours keeps no orphaned work
                return computed, True
    except KeyboardInterrupt:  # while the cluster started or closed
        _quiet_dask()
        return computed, True
    finally:
        bar.close()


def _quiet_dask() -> None:
    """What dask logs while its tasks are cancelled and the client closes is no news: one line says it all."""
    logging.getLogger("distributed").setLevel(logging.CRITICAL)
