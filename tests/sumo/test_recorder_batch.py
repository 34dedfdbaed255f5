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
