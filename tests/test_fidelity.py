"""The two fidelities apply the same probing rules: at the same targets they agree
on the contact point, the normal and the stiffness (noise-free tissue).

Measured with ``python -m analysis.fidelity`` on the 19 design targets of each
noise-free scenario (default mesher): contact points 17 to 27 um apart (max),
normals within 0.3 degrees, stiffness within -11.8 % to +1.9 % (the worst
where the servo falls short over a stiff feature). The bounds below are a
few times those, tight enough to catch a rule applied differently (a touch
0.1 mm off, a step miscounted, a normal from another hold)."""

import numpy as np
import pytest

from analysis.fidelity import probe_both, stiffness
from models.scenarios import LoadScenario


@pytest.mark.parametrize("name", ["silicone_artery"])
def test_both_fidelities_agree_at_the_same_targets(name):
    runs = probe_both(LoadScenario(name))
    contact, normal, k = [], [], []
    for a, b in zip(runs["dynamic"][0], runs["quasistatic"][0], strict=True):
        assert a.status == b.status == "ok", (a.note, b.note)
        assert a.n_samples == b.n_samples == 10
        contact.append(np.linalg.norm(a.contact_point - b.contact_point))
        normal.append(np.degrees(np.arccos(np.clip(a.normal @ b.normal, -1, 1))))
        k.append(stiffness(a) / stiffness(b) - 1)
    contact, normal, k = map(np.array, (contact, normal, k))
    assert contact.max() < 0.06e-3, f"contact points {contact.max() * 1e3:.3f} mm apart"
    assert normal.max() < 1.0, f"normals {normal.max():.2f} deg apart"
    assert np.median(np.abs(k)) < 0.02, f"stiffness median {np.median(np.abs(k)):+.1%}"
    assert np.abs(k).max() < 0.15, f"stiffness up to {np.abs(k).max():+.1%} apart"
