"""Run a per-subject function in parallel: a process pool on this machine, or a Dask cluster.

``compute.scheduler_address`` set: every job is submitted to that Dask
scheduler (``Client.submit``) and runs on one of its workers, whatever their
thread count (workers must see the same ``data/`` folders and import this
package). A worker lost mid-run has its jobs rescheduled on the others by the
scheduler; while the cluster has no worker at all for ``compute.worker_timeout_s``
the run stops with a :class:`ClusterError`, it never waits for ever.
Otherwise a process pool on this machine (joblib's reusable loky pool) with
``compute.n_jobs`` workers, fed as the caller takes the results
(:func:`map_local`), so results never pile up in memory. Results come back in
submission order either way, so outputs do not depend on the backend.

:func:`check_scheduler` is the start-up check of the address (the stages
that use the cluster call it from their ``validate``).
"""

from __future__ import annotations

import asyncio
import contextlib
import itertools
import logging
import os
import signal
import sys
import time
import warnings
from collections import deque
from collections.abc import Awaitable, Callable, Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor
from typing import Any, TypeVar

from pipeline.config import ComputeConfig
from pipeline.core.vocabulary.errors import ClusterError, ConfigError

log = logging.getLogger(__name__)

# loky (joblib's pool) restarts a worker whose memory grew by 300 MB since its first job (its leak
# guard; evaluate's workers build a model per fold and held-out subject) and warns when jobs were
# waiting meanwhile. It starts a new worker and no job is lost: the warning says nothing about the
# user's data, so it stays off the console.
warnings.filterwarnings("ignore", message="A worker stopped while some jobs were given to the executor",
                        category=UserWarning)

#: How often (s) a run on a cluster looks at the cluster while it waits for a result.
POLL_S = 0.5

J = TypeVar("J")  # a job record: everything one call needs (picklable)
R = TypeVar("R")  # what a call returns


def _client(compute_cfg: ComputeConfig) -> Any:
    """A client of ``compute.scheduler_address`` (connecting within ``compute.connect_timeout_s``)."""
    from distributed import Client

    make: Callable[..., Any] = Client  # its constructor is not annotated
    return make(compute_cfg.scheduler_address, timeout=compute_cfg.connect_timeout_s, set_as_default=False)


def check_scheduler(compute_cfg: ComputeConfig) -> None:
    """Start-up check: a Dask scheduler answers at ``compute.scheduler_address`` (nothing to do without one).

    It connects and asks the scheduler who it is, all within
    ``compute.connect_timeout_s`` (a port that accepts connections but speaks
    another protocol times out too, it does not hang).

    Raises
    ------
    ConfigError
        Naming ``compute.scheduler_address`` when no scheduler answers in time.
    """
    address = compute_cfg.scheduler_address
    if not address:
        return
    timeout = compute_cfg.connect_timeout_s
    # In a thread of its own: asyncio.run needs a thread with no running event loop (e.g. not a notebook's).
    with ThreadPoolExecutor(1) as pool:
        try:
            reply = pool.submit(asyncio.run, asyncio.wait_for(_identity(address, timeout), timeout)).result()
        except (OSError, TimeoutError) as exc:
            detail = f": {_first_line(exc)}" if str(exc).strip() else ""
            raise ConfigError(
                f"compute.scheduler_address={address!r}: no Dask scheduler answers there within {timeout:g} s "
                f"(compute.connect_timeout_s){detail}"
            ) from None
    if not (isinstance(reply, dict) and "n_workers" in reply):
        what = f"a Dask {reply['type']}" if isinstance(reply, dict) and "type" in reply else "something else"
        raise ConfigError(f"compute.scheduler_address={address!r} answers, but it is {what}, not a Dask scheduler")


async def _identity(address: str, timeout: float) -> Any:
    """What the Dask server at ``address`` says it is."""
    from distributed.comm.core import connect as untyped_connect

    connect: Callable[..., Awaitable[Any]] = untyped_connect  # not annotated
    comm = await connect(address, timeout=timeout)
    try:
        await comm.write({"op": "identity", "reply": True})
        return await comm.read()
    finally:
        comm.abort()


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


def map_subjects(
    fn: Callable[[J], R],
    jobs: Sequence[J],
    compute_cfg: ComputeConfig,
    *,
    desc: str,
    count: Callable[[R], int] | None = None,
    unit_count: str = "trials",
) -> Iterator[R]:
    """Yield ``fn(job)`` for every job, in order, with a progress bar.

    Parameters
    ----------
    fn : callable
        A module-level function of one job record (picklable, as the records are).
    jobs : sequence of job records
        One per subject (or fold): everything a call needs, e.g. a frozen dataclass.
    compute_cfg
        The ``compute`` config node (``n_jobs``, ``scheduler_address``,
        ``worker_timeout_s``, ``progress``).
    desc : str
        Progress bar label.
    count : callable, optional
        Maps a result to a number of trials, shown beside the subjects done.
    unit_count : str
        What ``count`` counts, on the bar.

    Raises
    ------
    ClusterError
        On a cluster: no worker for ``compute.worker_timeout_s``, the
        scheduler lost, or a job whose runs killed the scheduler's allowed
        number of workers.
    """
    from tqdm.auto import tqdm
    from tqdm.contrib.logging import logging_redirect_tqdm

    bar = tqdm(total=len(jobs), desc=desc, unit="subject", disable=not compute_cfg.progress)
    # Log lines go through tqdm while the bar is shown, so neither breaks the other.
    redirect = logging_redirect_tqdm() if compute_cfg.progress else contextlib.nullcontext()
    done = 0
    try:
        with redirect:
            if compute_cfg.scheduler_address:
                results = _on_cluster(fn, jobs, compute_cfg, compute_cfg.scheduler_address, desc, bar)
            else:
                results = _on_this_machine(fn, jobs, int(compute_cfg.n_jobs), bar)
            for result in results:
                if count is not None:
                    done += count(result)
                    bar.set_postfix_str(f"{done} {unit_count}")
                yield result
    finally:
        bar.close()


def _on_this_machine(fn: Callable[[J], R], jobs: Sequence[J], n_jobs: int, bar: Any) -> Iterator[R]:
    # map_local calls fn(*args): each record is the one argument.
    for result in map_local(fn, [(job,) for job in jobs], n_jobs):
        bar.update(1)
        yield result


#: Jobs in flight per worker in :func:`map_local` (running, or done and waiting to be taken).
IN_FLIGHT_PER_WORKER = 2


#: Thread-count variables of the workers' numeric libraries (the ones joblib's process pool sets).
THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "BLIS_NUM_THREADS",
               "VECLIB_MAXIMUM_THREADS", "NUMBA_NUM_THREADS", "NUMEXPR_NUM_THREADS")


def _worker_env(n_workers: int) -> dict[str, str]:
    """The workers' thread limits: the cores shared out (unless set in the environment), as joblib's pool does."""
    from joblib import cpu_count

    threads = str(max(cpu_count() // n_workers, 1))
    return {var: os.environ.get(var, threads) for var in THREAD_VARS}


#: ``prctl`` option (Linux, ``<sys/prctl.h>``): the signal a process gets when its parent ends.
PR_SET_PDEATHSIG = 1


def die_with_parent(parent_pid: int) -> None:
    """End this process when its parent ends (the initializer of :func:`map_local`'s workers; Linux only).

    loky's workers and their resource tracker outlive a parent that is killed
    (``kill -9`` of the run's process alone, an out-of-memory kill): nothing
    tells them, and they hold their memory until their idle timeout, or for
    ever while a job runs. The kernel's parent-death signal (``prctl
    PR_SET_PDEATHSIG``) sends this worker SIGKILL when the thread that started
    it ends: the run's main thread, or loky's manager thread, which ends only
    with its pool. A worker has nothing to save (results go to the parent).
    ``parent_pid`` is the parent it was started for: if that one already
    ended before the signal was armed, the worker ends now.
    """
    if not sys.platform.startswith("linux"):
        return
    import ctypes

    libc = ctypes.CDLL(None, use_errno=True)
    if libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0) != 0:
        log.debug("prctl(PR_SET_PDEATHSIG) failed: errno %d", ctypes.get_errno())
        return
    if os.getppid() != parent_pid:
        os.kill(os.getpid(), signal.SIGKILL)


#: The process pools :func:`map_local` used in this process (joblib's reusable one, kept between stages).
_POOLS: list[Any] = []


def release_workers() -> None:
    """Stop the worker processes of the pools this process used (when its run is over).

    Between jobs the workers hold nothing, so they are killed rather than
    asked to finish: loky's own shutdown at exit waits on each, 1-2 s after
    evaluate, whose workers hold the most memory. The pool is made anew if
    :func:`map_local` runs again.
    """
    while _POOLS:
        _POOLS.pop().shutdown(wait=True, kill_workers=True)


def map_local(fn: Callable[..., R], jobs: Sequence[tuple[Any, ...]], n_jobs: int) -> Iterator[R]:
    """Yield ``fn(*job)`` for every job, in order, from a pool of ``n_jobs`` processes on this machine (-1: all cores).

    ``jobs`` are argument tuples (:func:`map_subjects` passes each of its records as the one argument).

    At most :data:`IN_FLIGHT_PER_WORKER` jobs per worker are submitted ahead of
    the one the caller takes next, and a job is submitted only when the caller
    has taken a result: however slow the caller (e.g. writing each subject's
    rows), no more than that many results wait in memory. (joblib's
    ``Parallel`` hands a worker its next job when it finishes one, so the
    results of a slow consumer pile up, and with them memory that grows with
    the subject count.) ``n_jobs=1`` or a single job runs in this process, and
    inside a job of joblib's own (a sweep job) joblib runs them, as it runs
    nested work.
    """
    from joblib import Parallel, cpu_count, delayed
    from joblib.executor import get_memmapping_executor
    from joblib.parallel import get_active_backend

    n_workers = min(cpu_count() if n_jobs == -1 else n_jobs, len(jobs))
    if n_workers <= 1:
        for job in jobs:
            yield fn(*job)
        return
    if getattr(get_active_backend()[0], "nesting_level", 0):
        # Inside a joblib job (a sweep job of the joblib launcher): joblib's own choice for nested work (threads).
        yield from Parallel(n_jobs=n_workers, return_as="generator")(delayed(fn)(*job) for job in jobs)
        return
    # joblib's own reusable pool (the one its Parallel uses, so the two never clash), fed job by job.
    # Arguments are pickled to the workers, not memmapped: memmapped job arguments leave temporary files
    # that only joblib's Parallel cleans up (the resource tracker warns of them at exit).
    executor = get_memmapping_executor(n_workers, env=_worker_env(n_workers), max_nbytes=None,
                                       initializer=die_with_parent, initargs=(os.getpid(),))
    if executor not in _POOLS:
        _POOLS.append(executor)
    pending: deque[Any] = deque()
    todo = iter(jobs)
    try:
        for job in itertools.islice(todo, IN_FLIGHT_PER_WORKER * n_workers):
            pending.append(executor.submit(fn, *job))
        while pending:
            result = pending.popleft().result()
            for job in itertools.islice(todo, 1):
                pending.append(executor.submit(fn, *job))
            yield result
    finally:
        for future in pending:
            future.cancel()


def _on_cluster(
    fn: Callable[[J], R], jobs: Sequence[J], compute_cfg: ComputeConfig, address: str, desc: str, bar: Any
) -> Iterator[R]:
    """Submit every job to the cluster at ``address``, then yield the results in submission order."""
    from distributed import CancelledError
    from distributed.scheduler import KilledWorker

    try:
        client = _client(compute_cfg)
    except (OSError, TimeoutError) as exc:
        raise ClusterError(f"cannot reach the Dask scheduler at {address}: {_first_line(exc)}") from None
    with _without_tracebacks("distributed.client"), client:
        watch = _Watch(client, address, compute_cfg.worker_timeout_s, desc)
        workers = watch.workers()
        log.info("running on the Dask cluster at %s: %d worker(s), %d thread(s)", address, len(workers),
                 sum(workers.values()))
        if not workers:
            watch.no_worker("yet")
        # pure=False: every job is a task of its own, never merged with an equal-looking one.
        futures: list[Any] = [client.submit(fn, job, pure=False) for job in jobs]
        counted = 0  # jobs shown done on the bar

        def advance(finished: int) -> None:
            nonlocal counted
            if finished > counted:
                bar.update(finished - counted)
                counted = finished

        try:
            for i, future in enumerate(futures):
                while True:
                    try:
                        result = future.result(timeout=POLL_S)
                        break
                    except TimeoutError:
                        advance(i + sum(f.done() for f in futures[i:]))
                        watch.check(len(futures) - i)
                    except KilledWorker as exc:
                        raise ClusterError(
                            f"a {desc} job killed {exc.allowed_failures + 1} worker(s) of the Dask cluster at "
                            f"{address} (out of memory?); the scheduler gave it up"
                        ) from None
                    except CancelledError:
                        raise ClusterError(f"lost the Dask scheduler at {address} during {desc}") from None
                futures[i] = None  # its result may leave the worker's memory now
                advance(i + 1)
                yield result
        finally:
            for future in futures:
                if future is not None:
                    future.cancel()


class _NoTraceback(logging.Filter):
    def filter(self, record: logging.LogRecord) -> bool:
        return record.exc_info is None


@contextlib.contextmanager
def _without_tracebacks(name: str) -> Iterator[None]:
    """Drop the logger's records that carry a traceback (a lost scheduler: the :class:`ClusterError` says it)."""
    logger = logging.getLogger(name)
    quiet = _NoTraceback()
    logger.addFilter(quiet)
    try:
        yield
    finally:
        logger.removeFilter(quiet)


class _Watch:
    """Notices a cluster left with no worker, and for how long."""

    def __init__(self, client: Any, address: str, timeout_s: float, desc: str) -> None:
        self.client = client
        self.address = address
        self.timeout_s = timeout_s
        self.desc = desc
        self.since: float | None = None

    def workers(self) -> dict[str, int]:
        """Threads of each worker the scheduler has now."""
        from distributed import CancelledError

        try:
            return dict(self.client.nthreads(callback_timeout=max(self.timeout_s, 10.0)))
        except (OSError, TimeoutError, CancelledError) as exc:
            raise ClusterError(f"lost the Dask scheduler at {self.address}: {_first_line(exc)}") from None

    def no_worker(self, when: str) -> None:
        """Start the clock: the cluster has no worker ``yet`` or ``left``."""
        self.since = time.monotonic()
        log.warning(
            "the Dask cluster at %s has no worker %s: waiting up to %g s (compute.worker_timeout_s)",
            self.address, when, self.timeout_s,
        )

    def check(self, remaining: int) -> None:
        """Raise :class:`ClusterError` once the cluster has had no worker for ``timeout_s``."""
        if self.workers():
            self.since = None
        elif self.since is None:
            self.no_worker("left")
        elif time.monotonic() - self.since >= self.timeout_s:
            raise ClusterError(
                f"the Dask cluster at {self.address} has had no worker for {self.timeout_s:g} s "
                f"(compute.worker_timeout_s): {remaining} {self.desc} job(s) cannot run; "
                "start workers, or unset compute.scheduler_address to run on this machine"
            )
