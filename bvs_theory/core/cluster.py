"""The one Dask connection of sweeps, designs and certificates: ``--workers N`` or ``--scheduler ADDR``.

:func:`dask_client` opens a client on a new ``LocalCluster`` (``workers`` processes, one thread
each, no BLAS or OpenMP thread pools inside them: every task is serial) or on an existing
scheduler, and closes both at the end; with ``workers = 0`` and no scheduler it yields None, and
the caller runs everything in this process.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

__all__ = ["ClusterError", "SERIAL_THREADS", "dask_client", "worker_count"]

#: Each task is serial: no BLAS/OpenMP thread pools inside the worker processes.
SERIAL_THREADS = {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}


class ClusterError(ConnectionError):
    """The Dask scheduler cannot be reached, or a local cluster cannot start."""


def worker_count(workers: int | None) -> int:
    """The local workers asked for: the machine's cores when None."""
    return (os.cpu_count() or 1) if workers is None else workers


@contextmanager
def dask_client(workers: int | None = None, scheduler: str | None = None) -> Iterator[Any]:
    """A ``dask.distributed.Client`` for the duration of the ``with`` block, closed with its cluster after.

    Parameters
    ----------
    workers : int, optional
        Local worker processes (default: the machine's cores); 0 without ``scheduler`` yields None.
    scheduler : str, optional
        Address of an existing scheduler (``tcp://host:port``), used instead of a local cluster.

    Raises
    ------
    ClusterError
        The scheduler cannot be reached or the local cluster cannot start.
    """
    n_workers = worker_count(workers)
    if n_workers == 0 and scheduler is None:
        yield None
        return
    from dask.distributed import Client, LocalCluster  # heavy, and only where a cluster is asked for

    cluster = None
    try:
        if scheduler is None:
            cluster = LocalCluster(n_workers=n_workers, threads_per_worker=1, processes=True,
                                   dashboard_address=None, env=SERIAL_THREADS)
        client = Client(cluster if cluster is not None else scheduler, timeout="30s")
    except OSError as exc:
        if cluster is not None:
            cluster.close()
        raise ClusterError(f"cannot reach the Dask scheduler {scheduler or '(local)'}: {exc}") from None
    try:
        yield client
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
