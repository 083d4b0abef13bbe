"""Run a per-subject function in parallel: joblib on this machine, or a Dask cluster.

``compute.scheduler_address`` set: the jobs go to that Dask scheduler through
joblib's ``dask`` backend (workers must see the same ``data/`` folders).
Otherwise joblib's process pool with ``compute.n_jobs`` workers. Results come
back in submission order either way, so outputs do not depend on the backend.
"""

from __future__ import annotations

import contextlib
import logging
from collections.abc import Callable, Iterator, Sequence
from typing import Any

from joblib import Parallel, delayed, parallel_config

from pipeline.config import ComputeConfig

log = logging.getLogger(__name__)


@contextlib.contextmanager
def _backend(compute_cfg: ComputeConfig) -> Iterator[int]:
    address = compute_cfg.scheduler_address
    if address:
        from distributed import Client

        with Client(address) as client, parallel_config(backend="dask"):
            log.info("running on the Dask cluster at %s (%d workers)", address, len(client.scheduler_info()["workers"]))
            yield -1
    else:
        yield int(compute_cfg.n_jobs)


def map_subjects(
    fn: Callable[..., Any],
    jobs: Sequence[tuple],
    compute_cfg: ComputeConfig,
    *,
    desc: str,
    count: Callable[[Any], int] | None = None,
    unit_count: str = "trials",
) -> Iterator[Any]:
    """Yield ``fn(*job)`` for every job, in order, with a progress bar.

    Parameters
    ----------
    fn : callable
        A module-level function (picklable).
    jobs : sequence of tuple
        Arguments of each call (one per subject).
    compute_cfg
        The ``compute`` config node (``n_jobs``, ``scheduler_address``, ``progress``).
    desc : str
        Progress bar label.
    count : callable, optional
        Maps a result to a number of trials, shown beside the subjects done.
    """
    from tqdm.auto import tqdm

    with _backend(compute_cfg) as n_jobs:
        if n_jobs == 1 or (len(jobs) == 1 and not compute_cfg.scheduler_address):
            results: Iterator[Any] = (fn(*job) for job in jobs)
        else:
            results = Parallel(n_jobs=n_jobs, return_as="generator")(delayed(fn)(*job) for job in jobs)
        bar = tqdm(total=len(jobs), desc=desc, unit="subject", disable=not compute_cfg.progress)
        done = 0
        try:
            for result in results:
                if count is not None:
                    done += count(result)
                    bar.set_postfix_str(f"{done} {unit_count}")
                bar.update(1)
                yield result
        finally:
            bar.close()
