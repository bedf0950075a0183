"""The CAD model the estimator is handed, when it differs from the simulated organ.

A preoperative model is never the organ: segmentation smooths it, the organ
deforms between the scan and the operation, a calibration scales it. A
scenario's ``cad`` says how its CAD model differs (``CadConfig``): a smooth
deviation along the surface normals (a sum of plane waves of 20 to 40 mm
wavelength, scaled so that its largest magnitude over the vertices is the
amplitude asked for) and a scale error. The tissue the robot probes is
still the scenario's organ; only the estimator sees the CAD model.
"""

from dataclasses import dataclass, field

import numpy as np
import trimesh

from systems.estimation.errors import check_wavelength_range


@dataclass
class CadConfig:
    """How the CAD model differs from the simulated organ (nothing, by default)."""

    # The largest deviation along the normals, m (0: the exact organ).
    deviation_m: float = 0.0
    # ... made of n_waves plane waves with wavelengths drawn in this range, m.
    wavelength_range_m: list[float] = field(default_factory=lambda: [0.02, 0.04])
    n_waves: int = 6
    # ... drawn with this seed plus the session's.
    seed: int = 0
    # A scale error: the CAD model is (1 + scale_error) times the organ,
    # about the organ's vertex centroid.
    scale_error: float = 0.0

    @property
    def exact(self):
        return self.deviation_m == 0 and self.scale_error == 0

    def validate(self, label="cad"):
        if not self.deviation_m >= 0:
            raise ValueError(f"{label}.deviation_m: {self.deviation_m} must not be negative (m)")
        check_wavelength_range(self.wavelength_range_m, f"{label}.wavelength_range_m")
        if self.n_waves < 1:
            raise ValueError(f"{label}.n_waves: must be at least 1")
        if not -0.5 < self.scale_error < 0.5:
            raise ValueError(f"{label}.scale_error: {self.scale_error} must be within +-0.5")
        return self


def smooth_deviation(points, amplitude, wavelength_range, n_waves, rng):
    """A smooth scalar field over ``points`` whose largest magnitude there is ``amplitude``.

    A sum of ``n_waves`` plane waves cos(k . x + phase), each of a random
    direction and a wavelength uniform in ``wavelength_range``.
    """
    P = np.asarray(points, dtype=float)
    direction = rng.normal(size=(n_waves, 3))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    wavelength = rng.uniform(*wavelength_range, size=n_waves)
    k = direction * (2 * np.pi / wavelength)[:, None]
    phase = rng.uniform(0, 2 * np.pi, size=n_waves)
    field_ = np.cos(P @ k.T + phase).sum(axis=1)
    peak = np.max(np.abs(field_))
    return amplitude * field_ / peak if peak > 0 else np.zeros(len(P))


def cad_model(mesh_C, config, seed=0):
    """The CAD model of ``mesh_C`` (the simulated organ, frame C) that ``config`` describes.

    Args:
        mesh_C: The organ's surface (trimesh, m).
        config: ``CadConfig``.
        seed: The session's seed (added to ``config.seed``).

    Returns:
        A trimesh: ``mesh_C`` itself when the config is exact, else a new
        mesh with the same faces.
    """
    config.validate()
    if config.exact:
        return mesh_C
    V = np.asarray(mesh_C.vertices, dtype=float)
    rng = np.random.default_rng(config.seed + int(seed))
    if config.deviation_m > 0:
        d = smooth_deviation(V, config.deviation_m, config.wavelength_range_m, config.n_waves, rng)
        V = V + d[:, None] * np.asarray(mesh_C.vertex_normals, dtype=float)
    if config.scale_error:
        center = V.mean(axis=0)
        V = center + (1 + config.scale_error) * (V - center)
    return trimesh.Trimesh(vertices=V, faces=np.asarray(mesh_C.faces), process=False)
