"""Where the cases of a matrix run: a local process pool or a Dask cluster, behind one
interface."""

from __future__ import annotations

import os
from collections.abc import Iterable
from concurrent.futures import ProcessPoolExecutor, as_completed
from multiprocessing import get_context

from cosim.errors import ConfigError
from cosim.transports.lockstep.node_process import die_with_parent


class Executor:
    """One interface over a local process pool and a Dask cluster: ``map`` (results in
    order) and ``each`` (results as they finish)."""

    def __init__(self, workers: int, scheduler: str | None):
        self.workers, self.scheduler = workers, scheduler

    def __enter__(self):
        if self.scheduler:
            try:
                from distributed import Client
            except ImportError:
                raise ConfigError(
                    "--scheduler needs Dask distributed: pip install 'rbs-testbed[cluster]'"
                ) from None
            try:
                self.client = Client(self.scheduler, timeout=30)
            except OSError as exc:
                raise ConfigError(f"--scheduler {self.scheduler}: cannot connect: {exc}") from None
            self.pool = None
        else:
            if self.workers < 1:
                raise ConfigError(f"--workers must be 1 or more, got {self.workers}")
            self.client = None
            self.pool = ProcessPoolExecutor(
                self.workers,
                mp_context=get_context("spawn"),
                initializer=die_with_parent,  # a killed matrix leaves no worker behind
                initargs=(os.getpid(),),
            )
        return self

    def map(self, fn, items: Iterable, *args) -> list:
        if self.client is not None:
            return self.client.gather([self.client.submit(fn, i, *args, pure=False) for i in items])
        return [f.result() for f in [self.pool.submit(fn, i, *args) for i in items]]

    def each(self, fn, arglists: list[tuple]):
        if self.client is not None:
            from distributed import as_completed as done

            futures = [self.client.submit(fn, *a, pure=False) for a in arglists]
            for future in done(futures):
                yield future.result()
            return
        futures = [self.pool.submit(fn, *a) for a in arglists]
        try:
            for future in as_completed(futures):
                yield future.result()
        except BaseException:
            for f in futures:
                f.cancel()
            raise

    def __exit__(self, *exc):
        if self.client is not None:
            self.client.close()
        else:
            self.pool.shutdown(wait=True, cancel_futures=True)
