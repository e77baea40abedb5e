"""Run one task per file in this process or on a Dask cluster (``mvbench predict`` / ``distill teach``
with ``--workers N`` or ``--scheduler ADDRESS``).

- **In process** (the default): the tasks run one after another here.
- ``workers=N``: a local cluster of N worker processes (one thread each) is started for the run;
  with ``gpus_per_worker=G`` worker ``i`` gets ``CUDA_VISIBLE_DEVICES`` = the i-th group of G
  visible GPUs and the Dask resource ``GPU=G`` (:func:`mvbench.models.device.worker_gpus`).
- ``scheduler=ADDRESS``: an existing cluster; with ``gpus_per_worker=G`` each task asks for the
  resource ``GPU=G``, so only workers started with ``--resources GPU=1`` (one per GPU, each with its
  own ``CUDA_VISIBLE_DEVICES``) take it.

The task writes its own output (atomically) and returns a small status; the driver only collects
the statuses. It keeps one task per worker thread in flight, so a worker that dies (killed, out of
memory) had exactly one task: that task is submitted once more, and if its worker dies again it is
reported and the others go on. A local cluster runs with Dask's own retries off
(``distributed.scheduler.allowed-failures = 0``) so the one retry is mvbench's; an existing
scheduler's own setting (Dask's default 3) applies before it.
"""

from __future__ import annotations

import dataclasses
import logging
import os
import uuid
from collections.abc import Callable, Sequence
from typing import Any

from mvbench.errors import InputError


@dataclasses.dataclass(frozen=True)
class ClusterOptions:
    """Where tasks run: in process (both None), ``workers`` local processes or a ``scheduler``."""

    workers: int | None = None
    scheduler: str | None = None
    gpus_per_worker: int = 0
    retries: int = 1
    connect_timeout_s: float = 60.0

    @property
    def in_process(self) -> bool:
        return self.workers is None and self.scheduler is None

    def threads_per_task(self) -> int | None:
        """Inference threads per task on a local cluster (its share of this machine's cores)."""
        if self.workers is None or self.scheduler is not None:
            return None
        return max(
            (len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1)
            // int(self.workers),
            1,
        )


@dataclasses.dataclass
class Failed:
    """A task given up on: its worker died ``attempts`` times while running it."""

    job: Any
    attempts: int


def local_cluster(n_workers: int, gpus_per_worker: int = 0):
    """A Dask cluster of ``n_workers`` local processes, one thread each (see the module docstring)."""
    import dask
    from distributed import Nanny, Scheduler, SpecCluster

    from mvbench.models.device import worker_gpus

    gpus = worker_gpus(n_workers, gpus_per_worker) if gpus_per_worker else [None] * int(n_workers)
    workers = {}
    for i, devices in enumerate(gpus):
        options: dict = {
            "nthreads": 1,
            "host": "127.0.0.1",
            "dashboard": False,
            "silence_logs": logging.ERROR,
        }
        if devices is not None:
            options.update(env={"CUDA_VISIBLE_DEVICES": devices}, resources={"GPU": gpus_per_worker})
        workers[f"mvbench-{i}"] = {"cls": Nanny, "options": options}
    # the scheduler's HTTP endpoints (health, metrics) on a free port: never a user's dashboard port
    with dask.config.set({"distributed.scheduler.allowed-failures": 0}):
        scheduler = {"host": "127.0.0.1", "port": 0, "dashboard": False, "dashboard_address": ":0"}
        return SpecCluster(
            workers=workers, silence_logs=logging.ERROR, scheduler={"cls": Scheduler, "options": scheduler}
        )


def run_tasks(
    fn: Callable[[Any], Any],
    jobs: Sequence[Any],
    options: ClusterOptions,
    on_result: Callable[[Any, Any], None],
    label: str = "mvbench",
) -> list[Failed]:
    """``fn(job)`` for every job, here or on a cluster; ``on_result(job, result)`` in this process as
    each finishes (an exception there stops the run). Returns the jobs given up on.

    Raises:
        InputError: no worker reached the scheduler in time, or no worker offers the GPUs asked for.
    """
    if options.in_process:
        for job in jobs:
            on_result(job, fn(job))
        return []
    from distributed import Client, as_completed
    from distributed import KilledWorker

    cluster = None
    if options.scheduler is not None:
        try:
            client = Client(options.scheduler, timeout=options.connect_timeout_s)
        except (OSError, TimeoutError) as exc:
            raise InputError(
                None, f"--scheduler {options.scheduler}: no scheduler answered ({exc})"
            ) from None
    else:
        cluster = local_cluster(int(options.workers), options.gpus_per_worker)
        client = Client(cluster)
    try:
        try:  # a local cluster's workers are all starting: wait for them, so each gets its share at once
            n = 1 if cluster is None else int(options.workers)
            client.wait_for_workers(n, timeout=options.connect_timeout_s)
        except TimeoutError:
            raise InputError(
                None,
                f"--scheduler {options.scheduler}: no worker connected within "
                f"{options.connect_timeout_s:.0f} s",
            ) from None
        resources = {"GPU": options.gpus_per_worker} if options.gpus_per_worker else None
        if resources and options.scheduler is not None:
            _check_gpu_workers(client, options)
        run = uuid.uuid4().hex[:8]
        todo, attempts, index = list(range(len(jobs)))[::-1], [0] * len(jobs), {}
        failed: list[Failed] = []
        done = as_completed()

        def top_up() -> None:
            slots = max(sum(client.nthreads().values()), 1)
            while todo and done.count() < slots:
                i = todo.pop()
                attempts[i] += 1
                fut = client.submit(
                    fn, jobs[i], key=f"{label}-{run}-{i}-{attempts[i]}", pure=False, resources=resources
                )
                index[fut.key] = i
                done.add(fut)

        top_up()
        for fut in done:
            i = index.pop(fut.key)
            try:
                result = fut.result()
            except KilledWorker:
                if attempts[i] <= options.retries:
                    todo.append(i)  # next in line: the file is redone before the others go on
                else:
                    failed.append(Failed(jobs[i], attempts[i]))
            else:
                on_result(jobs[i], result)
            fut.release()
            top_up()
        return sorted(failed, key=lambda f: jobs.index(f.job))
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def _check_gpu_workers(client, options: ClusterOptions) -> None:
    info = client.scheduler_info()["workers"]
    if not any(w.get("resources", {}).get("GPU", 0) >= options.gpus_per_worker for w in info.values()):
        raise InputError(
            None,
            f"--scheduler {options.scheduler}: no worker offers GPU={options.gpus_per_worker} "
            f"(start one worker per GPU: CUDA_VISIBLE_DEVICES=N dask worker ADDRESS "
            f"--nthreads 1 --resources GPU=1)",
        )
