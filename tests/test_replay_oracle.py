"""The greedy, truth-knowing reference for the strategies on recorded sets."""

import pytest
from test_replay import lattice_dataset

from analysis.replay_oracle import first_at, greedy_oracle, map_iou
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
