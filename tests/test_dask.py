"""Sweeps on a local dask.distributed cluster: same result as in-process, lost workers retried."""
import os

import numpy as np
import pytest

distributed = pytest.importorskip("distributed")

from robofish.batch import run_batch  # noqa: E402

GRID = [{"f": f, "P3": p, "O3": o} for f in (0.8, 1.4) for p in (10.0, 25.0) for o in (0.0, 20.0)]
GRID.insert(3, {"f": 1.0, "P3": 15.0, "hydro3.c_L1": 1e12})   # diverges: must keep its index


@pytest.fixture(scope="module")
def client():
    cluster = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                       dashboard_address=None)
    c = distributed.Client(cluster)
    yield c
    c.close()
    cluster.close()


@pytest.fixture(scope="module")
def local_result():
    return run_batch("robofish", GRID, 1.0, record_dt=0.02, chunk_size=3, progress=False)


def test_sweep_on_a_local_cluster_equals_the_local_run(client, local_result):
    res = run_batch("robofish", GRID, 1.0, record_dt=0.02, chunk_size=3, scheduler=client, progress=False)
    np.testing.assert_array_equal(res.data, local_result.data)
    assert res.failures == local_result.failures and [f.member for f in res.failures] == [3]
    assert len({round(float(x), 9) for x in res["X"][-1] if np.isfinite(x)}) == len(GRID) - 1


def test_a_chunk_whose_worker_dies_is_retried(client, local_result, tmp_path):
    marker = str(tmp_path / "killed")

    class KillFirstTask(distributed.WorkerPlugin):
        """Kills the worker process the first time any worker starts a task."""

        def transition(self, key, start, finish, **kw):
            if finish == "executing" and not os.path.exists(marker):
                open(marker, "w", encoding="utf-8").close()
                os._exit(1)

    client.register_plugin(KillFirstTask(), name="kill-first-task")
    try:
        res = run_batch("robofish", GRID, 1.0, record_dt=0.02, chunk_size=3, scheduler=client, progress=False)
    finally:
        client.unregister_worker_plugin("kill-first-task")
    assert os.path.exists(marker)           # a worker really died mid-run
    np.testing.assert_array_equal(res.data, local_result.data)
    assert res.failures == local_result.failures
