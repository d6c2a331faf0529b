"""Independent runs side by side: ``--jobs N`` of the evaluation scripts.

Every run is a separate process (libsumo is one simulation per process, and a graph run's
nodes are processes anyway; the graph runner gives each its own ROS domain and episode id),
started with ``spawn`` so no simulator state is inherited. Results come back in the order
the runs were given, whatever order they finish in, so a table does not depend on ``N``;
``jobs=1`` runs them one after the other in this process, as before.
"""

from __future__ import annotations

import multiprocessing
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor
from typing import Any


def run_all(function: Callable[..., Any], calls: Sequence[tuple], jobs: int = 1) -> Iterator[Any]:
    """``function(*call)`` for every call, yielded in the calls' order, ``jobs`` at a time.

    ``function`` must be importable by name (a module-level function) and its arguments
    and result picklable when ``jobs`` > 1.
    """
    if jobs < 1:
        raise ValueError("jobs must be at least 1")
    if jobs == 1 or len(calls) <= 1:
        for call in calls:
            yield function(*call)
        return
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=min(jobs, len(calls)), mp_context=context) as pool:
        futures = [pool.submit(function, *call) for call in calls]
        for future in futures:
            yield future.result()
