"""The Dask path: the same jobs on a real two-process LocalCluster give exactly the local tables.

The machine may be shared with other test runs: the cluster gets a scratch directory and ports of
its own (two clusters sharing dask's default scratch space purge each other's worker directories,
and the default dashboard port 8787 is contended) and start-up timeouts meant for a loaded host.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from analysis.batch import run_batch
from analysis.cluster import check_address, cluster_results
from analysis.jobs import MetricsJob
from analysis.metrics import METRIC_NAMES
from dflog.errors import DflogError

distributed = pytest.importorskip("distributed")
dask = pytest.importorskip("dask")


@pytest.fixture(scope="module")
def recordings(simulated, tmp_path_factory: pytest.TempPathFactory) -> list[str]:
    folder = tmp_path_factory.mktemp("cluster")
    paths = [str(simulated(environment, seed, duration=2.0))
             for seed, environment in enumerate(("env1", "env3"), start=1)]
    (folder / "broken.mcap").write_bytes(b"not an mcap file")
    return [*paths, str(folder / "broken.mcap")]


@pytest.mark.slow  # measured over 3 s (pytest --durations)
def test_local_cluster_equals_the_local_run(recordings: list[str], tmp_path: Path) -> None:
    jobs = [MetricsJob(path, grids=("laser", "fused", "conventional")) for path in recordings]
    local = run_batch(jobs, workers=1, progress=False)
    # workers connect to the scheduler within 30 s by default: too short on a loaded host
    with dask.config.set({"distributed.comm.timeouts.connect": "120s"}), distributed.LocalCluster(
            n_workers=2, processes=True, threads_per_worker=1, scheduler_port=0,
            dashboard_address=":0", local_directory=str(tmp_path)) as cluster:
        assert len(cluster.scheduler_info["workers"]) == 2
        remote = run_batch(jobs, cluster=cluster.scheduler_address, progress=False)
    assert local.metrics.height == 2 * 3 * len(METRIC_NAMES)
    assert remote.metrics.equals(local.metrics)
    assert remote.table1.equals(local.table1)
    assert local.table1.height == 8      # env1 P1-P4, env3 H1-H4
    assert [recording for recording, _ in remote.problems] == [recordings[2]]
    assert remote.problems == local.problems


def test_unreachable_scheduler_is_a_clear_error_before_any_job() -> None:
    # Port 9 (discard) on loopback: nothing listens there. The call itself refuses, before a
    # job is sent or a progress bar drawn.
    with pytest.raises(DflogError,
                       match=r"cannot reach the Dask scheduler at tcp://127\.0\.0\.1:9 "):
        cluster_results("tcp://127.0.0.1:9", [MetricsJob("a.mcap")], lambda job: None,
                        connect_timeout_s=0.5)


@pytest.mark.parametrize("address", ["127.0.0.1:8786", "tcp://host", "tcp://host:0",
                                     "http://host:8786", "tcp://host:99999"])
def test_scheduler_address_must_be_tcp_host_port(address: str) -> None:
    with pytest.raises(DflogError, match="expected a scheduler address tcp://HOST:PORT"):
        check_address(address)
    assert check_address("tcp://10.0.0.5:8786") == "tcp://10.0.0.5:8786"


@pytest.mark.slow  # measured over 3 s (pytest --durations)
def test_a_study_on_the_cluster_equals_the_local_study(recordings: list[str],
                                                        tmp_path: Path) -> None:
    from analysis.study import run_study
    from analysis.study_spec import parse_spec

    spec = parse_spec({"study": {"metrics": ["f1", "match_bits"]},
                       "configuration": [{"name": "df"},
                                         {"name": "ct", "grid": "common_threshold"}],
                       "recordings": {"files": recordings[:2]},
                       "pair": [{"a": "df", "b": "ct"}]}, "spec.toml")
    local = run_study(spec, recordings, progress=False)
    with dask.config.set({"distributed.comm.timeouts.connect": "120s"}), distributed.LocalCluster(
            n_workers=2, processes=True, threads_per_worker=1, scheduler_port=0,
            dashboard_address=":0", local_directory=str(tmp_path)) as cluster:
        remote = run_study(spec, recordings, cluster=cluster.scheduler_address, progress=False)
    assert local.results.height == 2 * 2 * 2  # the broken recording is left out
    assert remote.results.equals(local.results)
    assert remote.pairs.equals(local.pairs)
    assert [recording for recording, _ in remote.failures] == [recordings[2]]
