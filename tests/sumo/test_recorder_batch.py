"""The recorder's per-chunk platoon stats (written per change of the (topology, ids) pair, not
per sample) and its masked chunks (vehicles entering and leaving) against per-sample
references."""

import numpy as np

from platoonctl.core.topology import Topology
from platoonctl.sumo.recorder import Recorder, chunk_metrics, column


def _topo(z: list[int], size: list[int]) -> Topology:
    n = len(z)
    return Topology(platoon_id=np.zeros(n, np.int32), z=np.array(z, np.int32),
                    size=np.array(size, np.int32), pattern=np.zeros(n, np.int8),
                    headway_s=np.zeros(n), joined=np.zeros(n, bool))


def test_platoon_stats_follow_topology_and_ids_changes(tmp_path):
    rec = Recorder(tmp_path, 20.0, 5.0, chunk=4, write_wide=False)
    ids2, ids3 = ["a", "b"], ["a", "b", "c"]
    t2, t3 = _topo([1, 2], [2, 2]), _topo([1, 2, 0], [2, 2, 0])
    # (ids, topology, expected n_platoons, mean size, max size); chunks of 4 samples
    plan = [(ids2, t2, 1, 2, 2), (ids2, t2, 1, 2, 2), (ids2, None, 0, 0, 0),
            (ids2, t2, 1, 2, 2), (ids2, t2, 1, 2, 2), (ids3, t2, 0, 0, 0),
            (ids3, t3, 1, 2, 2), (ids3, t3, 1, 2, 2), (ids3, t3, 1, 2, 2),
            (ids2, t3, 0, 0, 0), (ids2, t2, 1, 2, 2)]
    for k, (ids, topo, *_) in enumerate(plan):
        n = len(ids)
        rec.sample(0.1 * k, ids, np.arange(n, 0, -1) * 10.0, np.full(n, 20.0), np.zeros(n), topo)
    rec.close()
    ts = rec.timeseries()
    want = np.array([p[2:] for p in plan], dtype=np.float64)
    got = np.stack([column(ts, c) for c in ("n_platoons", "platoon_mean_size",
                                            "platoon_max_size")], 1)
    np.testing.assert_array_equal(got, want)


def test_masked_chunk_rows_equal_per_sample_rows():
    """A chunk with vehicles entering, leaving and overtaking: each row equals the row of that
    sample computed alone (its own vehicles only, in road order)."""
    rng = np.random.default_rng(3)
    m, n = 300, 12
    P = rng.uniform(0, 1000, (m, n))
    V = rng.uniform(0, 30, (m, n))
    A = rng.uniform(-3, 3, (m, n))
    absent = rng.random((m, n)) < 0.3
    P[absent] = V[absent] = A[absent] = np.nan
    t, topo = np.arange(m) * 0.1, np.zeros((m, 3))
    block = chunk_metrics(t, P, V, A, topo, 20.0, 5.0)
    for r in range(0, m, 7):
        keep = ~absent[r]
        o = np.argsort(-P[r, keep], kind="stable")
        one = chunk_metrics(t[r:r + 1], P[r, keep][o][None], V[r, keep][o][None],
                            A[r, keep][o][None], topo[r:r + 1], 20.0, 5.0)
        np.testing.assert_allclose(block[r], one[0], rtol=1e-12, equal_nan=True)


def test_wide_tables_wait_on_disk_and_equal_the_samples(tmp_path):
    """speeds/positions.parquet hold every sample of every vehicle ever seen (NaN where absent);
    their chunks wait in the run directory's spill folder, which is gone once the run closes."""
    import pyarrow.parquet as pq

    from platoonctl.sumo.recorder import SPILL_DIR

    rec = Recorder(tmp_path, 20.0, 5.0, chunk=3)
    plan = [["a", "b"], ["a", "b"], ["a", "b"], ["a", "b", "c"], ["b", "c"], ["b", "c"],
            ["c"]]
    want_v: dict[str, list[float]] = {"a": [], "b": [], "c": []}
    for k, ids in enumerate(plan):
        n = len(ids)
        speeds = 20.0 + k + np.arange(n, dtype=np.float64) / 8  # exact in float32
        rec.sample(0.1 * k, ids, np.arange(n, 0, -1) * 10.0 + k, speeds, np.zeros(n), None)
        for v in want_v:
            want_v[v].append(float(speeds[ids.index(v)]) if v in ids else np.nan)
        if k == 4:  # a chunk has been flushed: it waits on disk, not in memory
            assert any((tmp_path / SPILL_DIR).iterdir())
    rec.close()
    assert not (tmp_path / SPILL_DIR).exists()
    got = pq.read_table(tmp_path / "speeds.parquet")
    np.testing.assert_allclose(got.column("t").to_numpy(), 0.1 * np.arange(len(plan)))
    for v, col in want_v.items():
        np.testing.assert_array_equal(got.column(v).to_numpy(), np.float32(col))
