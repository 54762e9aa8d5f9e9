"""A robustness study's batches on Dask: a local cluster of single-threaded worker processes or
an existing scheduler given by address (:func:`run_on_dask`), how many local workers are allowed
(:func:`max_workers`), and this process's environment kept as it was around a local cluster.

Each batch gives the same outcomes wherever it runs (:mod:`twip_codegen.studies.robustness`), so
the results, put back in batch order, are the in-process study's bit for bit.
"""

from __future__ import annotations

import gc
import os
from contextlib import contextmanager

from ..core.errors import InputError
from ..core.extras import require

__all__ = ["run_on_dask", "max_workers", "SCHEDULER_TIMEOUT"]

# Seconds to wait for a Dask scheduler given by address before giving up with one line.
SCHEDULER_TIMEOUT = 10.0


def max_workers() -> int:
    """Local Dask workers allowed: 4 per CPU core (each is a single-threaded process; beyond
    that they only wait for a core, holding their memory)."""
    return 4 * max(1, os.cpu_count() or 1)


def run_on_dask(run_batch, args: tuple, batches: list[list[int]], workers: int | None = None,
                scheduler: str | None = None, count=None, timeout: float | None = None) -> list[dict]:
    """``run_batch(*args, batch)`` for every batch, on a local cluster of ``workers`` processes
    (``scheduler`` None) or on the scheduler at address ``scheduler``; the outcome dicts of every
    batch, in batch order (each batch's first outcome's ``"sample"`` is its first index).

    ``count``: called with the number of samples done so far after each batch that comes back
    (default: nothing).  ``timeout``: seconds to wait for the scheduler (default
    :data:`SCHEDULER_TIMEOUT`); one that cannot be reached in that time is an :class:`InputError`.
    The cluster and the client are closed at the end, also on an error.
    """
    distributed = require("dask.distributed", "--workers and --scheduler (Dask)")
    LocalCluster, as_completed = distributed.LocalCluster, distributed.as_completed
    done = 0
    results: list[dict] = []
    cluster = client = None
    with _environment_kept():
        try:
            if scheduler is None:
                cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                       dashboard_address=None)
            client = _client(cluster if cluster is not None else scheduler,
                             SCHEDULER_TIMEOUT if timeout is None else timeout)
            futures = [client.submit(run_batch, *args, b, pure=False) for b in batches]
            by_first = {}
            for future in as_completed(futures):
                part = future.result()
                by_first[part[0]["sample"]] = part
                done += len(part)
                if count is not None:
                    count(done)
            for b in batches:
                results.extend(by_first[b[0]])
        finally:
            if client is not None:
                client.close()
            if cluster is not None:
                cluster.close()
    return results


@contextmanager
def _environment_kept():
    """This process's environment as it was before, once the block ends (also on an error).
    distributed's Nanny writes its ``distributed.nanny.pre-spawn-environ`` settings
    (``OMP_NUM_THREADS=1``, ``MALLOC_TRIM_THRESHOLD_``, ...) into the parent's ``os.environ``
    before it spawns each worker of a local cluster, and leaves them there: every later batch of
    this process would run on one thread (:func:`twip_codegen.sim.simulate.default_threads` reads
    ``OMP_NUM_THREADS``)."""
    saved = dict(os.environ)
    try:
        yield
    finally:
        for key in set(os.environ) - set(saved):
            del os.environ[key]
        os.environ.update(saved)


def _handshake(address: str, timeout: float) -> None:
    """Connect to ``address`` and read the scheduler's handshake within ``timeout`` seconds in
    all, or raise ``TimeoutError``.  ``Client(address, timeout=...)`` bounds the connection but
    not distributed's handshake read (``distributed.comm.core.connect``): a listener that accepts
    and never answers held it for ever (issue 34: still waiting at 105 s)."""
    import asyncio

    from distributed.comm import connect

    async def probe():
        comm = await asyncio.wait_for(connect(address, timeout=timeout), timeout)
        await comm.close()
    from concurrent.futures import ThreadPoolExecutor
    try:        # on a thread of its own: the caller may be inside an event loop (a notebook)
        with ThreadPoolExecutor(1) as pool:
            pool.submit(asyncio.run, probe()).result()
    except asyncio.TimeoutError:
        raise TimeoutError(f"no handshake within {timeout:g} s") from None


def _client(address, timeout: float):
    """A Dask client; an address that cannot be reached within ``timeout`` seconds, or a malformed
    one, is one :class:`InputError`."""
    Client = require("dask.distributed", "--scheduler (Dask)").Client
    if not isinstance(address, str):
        return Client(address)
    try:
        _handshake(address, timeout)
        return Client(address, timeout=timeout)
    except (OSError, TimeoutError, ValueError, TypeError) as err:
        reason = str(err).splitlines()[0] if str(err) else type(err).__name__
    # The half-made Client lives on in reference cycles (its traceback's frames).  Collected at
    # some later moment, its __del__ closes it from whatever thread the collector runs in; when
    # that is a thread being started by the next Client, which holds distributed's loop-runner
    # lock while it waits for the thread, the two wait for each other for ever (seen in the
    # suite).  Collect it here, on this thread, while no lock of distributed is held.
    gc.collect()
    raise InputError(f"--scheduler {address!r}: cannot reach a Dask scheduler there within "
                     f"{timeout:g} s ({reason}); give its address as tcp://host:port")
