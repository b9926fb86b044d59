"""Where a report's runs run: a local process pool, or a Dask cluster.

Every report takes any :class:`concurrent.futures.Executor`
(``executor=``); :func:`executor` makes the one a command line asks for.
With ``scheduler`` (a Dask scheduler address such as
``tcp://10.0.0.5:8786``, or a ``dask.distributed.Client``), runs go to that
cluster through ``Client.get_executor()``; its workers need this package
installed (``pip install 'dask[distributed]'``, the ``cluster`` extra, on each). Results do not depend
on where a run ran: each run is deterministic and carries its own inputs.
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import os


@contextlib.contextmanager
def executor(scheduler=None, workers: int | None = None, timeout: float = 30.0):
    """A context manager yielding an executor: a process pool of ``workers``
    (default: the cores) without ``scheduler``, else the Dask cluster's
    (``timeout``: seconds to wait for the scheduler)."""
    if scheduler is None:
        with local_pool(workers) as pool:
            yield pool
        return
    try:
        from dask.distributed import Client
    except ImportError:
        raise ValueError("--scheduler needs dask.distributed: pip install 'dask[distributed]' (the 'cluster' extra)") \
            from None
    if isinstance(scheduler, Client):
        yield scheduler.get_executor()
        return
    try:
        client = Client(scheduler, timeout=timeout)
    except (OSError, TimeoutError) as e:
        raise ValueError(f"could not reach the Dask scheduler at {scheduler!r}: {e}") from None
    try:
        yield client.get_executor()
    finally:
        client.close()


def each_run(fn, scene: str, values, what: str, unit: str, executor=None,
             progress: bool = True):
    """``(value, fn(scene, value))`` for every value, in the order the runs end:
    each run through ``executor`` (a process pool by default; :func:`given_or_pool`)
    under a progress bar of ``what`` per ``unit``."""
    from ..progress import bar
    with given_or_pool(executor) as ex:
        jobs = {ex.submit(fn, scene, v): v for v in values}
        with bar(len(jobs), what, unit, enabled=progress) as pb:
            for fut in cf.as_completed(jobs):
                yield jobs[fut], fut.result()
                pb.update()


def given_or_pool(executor=None):
    """A context manager yielding ``executor``, or a process pool of this
    machine's cores (shut down on exit) when it is None."""
    return contextlib.nullcontext(executor) if executor is not None else local_pool()


@contextlib.contextmanager
def local_pool(workers: int | None = None):
    with cf.ProcessPoolExecutor(max_workers=workers or os.cpu_count() or 1) as pool:
        yield pool
