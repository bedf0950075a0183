"""The ground-truth map is kept by content and read back, not made again."""

import dataclasses
import os

import numpy as np
import pytest

from diagrams.ground_truth import cached_scenario_ground_truth, ground_truth_key
from diagrams.static_probe import StaticProbe
from models.scenarios import load_scenario, organ_mesh
from models.world import populate_world

SPACING = 6e-3  # a coarse grid: the cache's behaviour, not the map


@pytest.fixture(scope="module")
def world():
    scenario = load_scenario("multimodal")
    mesh = organ_mesh(scenario)
    probe = StaticProbe(
        lambda plant: populate_world(plant, scenario, mesh), scenario.probe.radius_m
    )
    return scenario, mesh, probe


def test_a_second_call_reads_the_same_map_from_the_cache(world, tmp_path, monkeypatch):
    monkeypatch.setenv("PALPATION_CACHE", str(tmp_path))
    scenario, mesh, probe = world
    made = cached_scenario_ground_truth(scenario, mesh, probe, spacing=SPACING)
    assert not made.cached
    files = os.listdir(tmp_path / "ground_truth")
    assert len(files) == 1 and files[0].endswith(".npz")
    read = cached_scenario_ground_truth(scenario, mesh, probe, spacing=SPACING)
    assert read.cached and read.wall_time_s < made.wall_time_s
    for name in ("grid", "points", "normals", "stiffness"):
        np.testing.assert_array_equal(getattr(read, name), getattr(made, name))
    np.testing.assert_array_equal(read.roi.vertices, made.roi.vertices)


def test_the_key_follows_the_tissue_and_pose_not_the_sensor(world):
    scenario, mesh, probe = world
    key = ground_truth_key(scenario, mesh, probe, SPACING)
    noisy = dataclasses.replace(
        scenario, sensor=dataclasses.replace(scenario.sensor, force_noise_N=0.1)
    )
    assert ground_truth_key(noisy, mesh, probe, SPACING) == key
    softer = dataclasses.replace(
        scenario, organ=dataclasses.replace(scenario.organ, base_modulus_Pa=1e5)
    )
    assert ground_truth_key(softer, mesh, probe, SPACING) != key
    moved = mesh.copy().apply_translation([1e-4, 0.0, 0.0])
    assert ground_truth_key(scenario, moved, probe, SPACING) != key
    assert ground_truth_key(scenario, mesh, probe, 2 * SPACING) != key


def test_an_unreadable_cache_file_is_made_again_with_a_warning(world, tmp_path, monkeypatch):
    monkeypatch.setenv("PALPATION_CACHE", str(tmp_path))
    scenario, mesh, probe = world
    made = cached_scenario_ground_truth(scenario, mesh, probe, spacing=SPACING)
    (path,) = (tmp_path / "ground_truth").iterdir()
    path.write_bytes(b"not an npz")
    with pytest.warns(UserWarning, match="cannot be read.*making it again"):
        again = cached_scenario_ground_truth(scenario, mesh, probe, spacing=SPACING)
    assert not again.cached
    np.testing.assert_array_equal(again.stiffness, made.stiffness)
    # ... and the file is whole again.
    assert cached_scenario_ground_truth(scenario, mesh, probe, spacing=SPACING).cached


def test_the_cache_can_be_turned_off(world, tmp_path, monkeypatch):
    monkeypatch.setenv("PALPATION_CACHE", str(tmp_path))
    monkeypatch.setenv("PALPATION_GROUND_TRUTH_CACHE", "0")
    scenario, mesh, probe = world
    truth = cached_scenario_ground_truth(scenario, mesh, probe, spacing=SPACING)
    assert not truth.cached
    assert not (tmp_path / "ground_truth").exists()
