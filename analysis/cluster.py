"""Run metrics jobs on a Dask distributed cluster (``dflog metrics --cluster tcp://HOST:PORT``).

``distributed`` is the optional extra ``dflog[cluster]``; it is imported only here, when a cluster
is asked for. The workers need the same dflog installed and the recordings at the same paths
(a shared file system).
"""

from __future__ import annotations

import re
from collections.abc import Callable, Generator, Sequence
from types import ModuleType
from typing import TYPE_CHECKING

from analysis.jobs import MetricsJob, RecordingResult
from dflog.errors import DflogError

if TYPE_CHECKING:
    from distributed import Client

CONNECT_TIMEOUT_S = 10.0
_ADDRESS = re.compile(r"^tcp://(?P<host>[^:/\s]+|\[[0-9a-fA-F:]+\]):(?P<port>\d{1,5})$")


def check_address(address: str) -> str:
    """``address`` if it is tcp://HOST:PORT with a port in 1..65535, else DflogError."""
    match = _ADDRESS.match(address)
    if match is None or not 0 < int(match["port"]) < 65536:
        raise DflogError(f"--cluster {address!r}: expected a scheduler address tcp://HOST:PORT")
    return address


def _distributed() -> ModuleType:
    try:
        import distributed
    except ImportError as error:
        raise DflogError("--cluster needs the Dask distributed package: install the optional "
                         "extra 'dflog[cluster]' (pip install 'dflog[cluster]')") from error
    return distributed


def check_reachable(address: str, connect_timeout_s: float = CONNECT_TIMEOUT_S) -> None:
    """Connect to the scheduler at ``address`` and leave again: DflogError when it cannot be
    reached, so a command can refuse before it writes anything."""
    _connect(address, connect_timeout_s)[1].close()


def _connect(address: str, connect_timeout_s: float) -> tuple[ModuleType, Client]:
    check_address(address)
    distributed = _distributed()
    try:
        return distributed, distributed.Client(address, timeout=connect_timeout_s)
    except (OSError, TimeoutError) as error:
        raise DflogError(f"cannot reach the Dask scheduler at {address} within "
                         f"{connect_timeout_s:g} s ({error}): expected a running "
                         "'dask scheduler' there") from error


def cluster_results(address: str, jobs: Sequence[MetricsJob],
                    evaluate: Callable[[MetricsJob], RecordingResult],
                    connect_timeout_s: float = CONNECT_TIMEOUT_S
                    ) -> Generator[tuple[int, RecordingResult], None, None]:
    """(job index, result) as the cluster's workers finish them.

    Connects at the call: a bad address or an unreachable scheduler is a DflogError before any
    job is sent. A job that raises on a worker (or whose worker dies) becomes a failed result.
    """
    distributed, client = _connect(address, connect_timeout_s)
    return _results(distributed, client, jobs, evaluate)


def _results(distributed: ModuleType, client: Client, jobs: Sequence[MetricsJob],
             evaluate: Callable[[MetricsJob], RecordingResult]
             ) -> Generator[tuple[int, RecordingResult], None, None]:
    try:
        futures = client.map(evaluate, list(jobs), pure=False)
        index_of = {future.key: index for index, future in enumerate(futures)}
        for future in distributed.as_completed(futures):
            index = index_of[future.key]
            try:
                yield index, future.result()
            except Exception as error:
                yield index, RecordingResult(jobs[index].recording,
                                             failure=f"{type(error).__name__}: {error}")
    finally:
        client.close()
