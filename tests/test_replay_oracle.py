"""The greedy, truth-knowing reference for the strategies on recorded sets."""

import numpy as np
import pytest
from test_replay import lattice_dataset

from analysis.replay_oracle import (
    blind_search,
    farthest_point_order,
    first_at,
    greedy_oracle,
    map_iou,
    stiff_clusters,
    touches_every_cluster,
)
from systems.estimation.replay import RecordedWorld, ground_truth, replay


@pytest.fixture(scope="module")
def lattice():
    return lattice_dataset()


def test_each_greedy_probe_is_the_one_that_raises_the_iou_most(lattice):
    """Checked by brute force over every unused recorded probe: the first
    probe's IoU is the best any single probe gives after the design, and the
    design's IoU is that of the replay's own first 19 answers."""
    ious, ceiling = greedy_oracle(lattice, 2, gp="log", grid_n=40)
    truth = ground_truth(lattice, grid_n=40)
    world = RecordedWorld(lattice)
    ids = [r.probe_id for r in world.records]
    design = replay(lattice, "lse", n_probes=0, grid_n=40, truth=truth, gp_hyperparameters="log")
    chosen = [ids.index(s["slot"]) for s in design.steps]
    assert ious[0] == pytest.approx(design.steps[-1]["iou"])
    singles = [map_iou(world, chosen + [j], truth) for j in range(len(ids)) if j not in chosen]
    assert ious[1] == pytest.approx(max(singles))
    assert ious[1] > ious[0]  # the blob is there to be found
    assert len(ious) == 3 and 0 <= ceiling <= 1
    assert ceiling == pytest.approx(map_iou(world, range(len(ids)), truth))


def test_first_at_counts_probes_after_the_design():
    assert first_at([0.1, 0.5, 0.8, 0.9], 0.8) == 2
    assert first_at([0.1, 0.5], 0.8) is None


def test_the_oracle_says_what_it_cannot_do(lattice):
    with pytest.raises(ValueError, match="use 'fixed' or 'log'"):
        greedy_oracle(lattice, 1, gp="log_ml", grid_n=40)
    with pytest.raises(ValueError, match="usable probes are left after the design"):
        greedy_oracle(lattice, 10_000, grid_n=40)


def test_touching_every_cluster_counts_the_order_after_the_design():
    clusters = [np.array([1, 2]), np.array([5]), np.array([8, 9])]
    assert touches_every_cluster([3, 9, 4, 5], design=[0, 2], clusters=clusters) == 4
    assert touches_every_cluster([3], design=[1, 5, 8], clusters=clusters) == 0
    assert touches_every_cluster([3, 4], design=[1], clusters=clusters) is None


def test_the_farthest_point_order_fills_the_gaps_first():
    xy = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [3.0, 0.0], [4.0, 0.0]])
    order = farthest_point_order(xy, start=[0])
    assert order[0] == 4  # the far end, then the middle
    assert order[1] == 2
    assert sorted(order) == [1, 2, 3, 4]


def test_the_blind_search_must_find_the_one_blob():
    # Probes 4 mm apart: the blob's flanks fall below the threshold within
    # one spacing, so no probe outside the cluster reveals it.
    sparse = lattice_dataset(spacing_mm=4.0, n=9)
    truth = ground_truth(sparse, grid_n=40)
    world = RecordedWorld(sparse)
    (blob,) = stiff_clusters(world, truth.threshold)
    assert np.sum(world.stiffness > truth.threshold) == len(blob) > 1
    found = blind_search(sparse, grid_n=40, n_orders=20)
    assert found["clusters"] == [len(blob)]
    # Without the blob's probes the map has no stiff region to match.
    assert found["without"][0] < 0.2 < found["ceiling"]
    n_rest = len(world.records) - 19
    assert 0 <= found["farthest"] <= n_rest
    assert found["uniform"].shape == (20,) and np.all(found["uniform"] <= n_rest)
    again = blind_search(sparse, grid_n=40, n_orders=20)
    np.testing.assert_array_equal(found["uniform"], again["uniform"])  # seeded


def test_on_dense_probes_a_clusters_neighbours_map_it(lattice):
    # 2 mm apart, the probes beside the blob read its flank: the map without
    # the blob's own probes still finds most of it (a strategy may follow
    # them, so the blind search's count is not a bound for every set).
    found = blind_search(lattice, grid_n=40, n_orders=5)
    assert found["without"][0] > 0.8 * found["ceiling"]
