"""Work handed to a second thread while the caller goes on: for library calls that
release the GIL (numpy's loops and partitions, hashlib, pyarrow's Parquet writer), so
that on a machine with a free core they cost no wall time and on a busy one nothing is
lost. The numbers are those of the call made in line. One mechanism for every such job
of calib (hashing the inputs, writing samples.parquet, the in-situ fit's side estimates).
"""

from __future__ import annotations

from concurrent.futures import Future, ThreadPoolExecutor


def in_background(function, *args) -> Future:
    """`function(*args)` on a thread of its own; its result (or its error) from the
    Future's ``result()``."""
    pool = ThreadPoolExecutor(1, thread_name_prefix=f"calib-{getattr(function, '__name__', 'job')}")
    try:
        return pool.submit(function, *args)
    finally:
        pool.shutdown(wait=False)  # the thread ends with its job
