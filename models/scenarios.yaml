# The paper's four examples (Ayvali et al. 2016, Table II), as simulated scenarios.
# SI units; poses as Drake Transform schemas. X_CR is the true registration
# (robot frame R in the CAD frame C); the organ sits in the world at X_CR^-1.
#
# Stiffness. The real phantom and liver are soft (recorded line-fit slopes of
# about 170 N/m for the silicone and 100 N/m for the liver): at the paper's
# 0.5 N contact and 0.1 N force noise such tissue leaves little signal in a
# 3 mm probe. The baselines here are chosen so that the paper's protocol
# reads a line-fit slope of several hundred N/m (0.5 N is reached a couple of
# millimetres deep, and Example 2's 0.1 N noise is under a tenth of the
# signal). What a modulus reads depends on the tetrahedral mesh too (Drake's
# field is E dist / H, H the mesh's deepest vertex): `python -m
# analysis.bench_tetmesh` prints each scenario's ground-truth median with
# each mesher.
# The features' moduli give the real data's contrasts, 3x to 10x over the
# baseline (the silicone set's features read 8x and 25x, the liver's 2x-4x).
#
# Speed against accuracy (analysis/bench_probe_cycle.py): every scenario runs
# the plant at h = 2 ms with a 2 mm probe tessellation. Against h = 1 ms and
# 1 mm that is 2.4x faster per probe cycle; the probe then reads about 5 %
# less force than the exact hydroelastic law at 3 mm (the ground truth uses
# the same probe, so dynamic and static agree as well as at 1 mm: -2 % mean).

multimodal:
  description: "Example 1: several stiff blobs under the silicone-like organ, no noise."
  probe: { radius_m: 0.009, resolution_hint_m: 0.001 }
  organ:
    generator: silicone_phantom
    base_modulus_Pa: 1.5e5
    features:
      - { kind: blob, modulus_Pa: 5.0e5, burial_depth_m: 0.0005, center_xy_m: [-0.010, 0.008], semi_axes_m: [0.005, 0.005, 0.003] }
      - { kind: blob, modulus_Pa: 8.0e5, burial_depth_m: 0.001, center_xy_m: [0.010, -0.008], semi_axes_m: [0.006, 0.004, 0.003] }
      - { kind: blob, modulus_Pa: 4.0e5, burial_depth_m: 0.0005, center_xy_m: [0.009, 0.011], semi_axes_m: [0.004, 0.004, 0.0025] }
      - { kind: blob, modulus_Pa: 6.0e5, burial_depth_m: 0.001, center_xy_m: [-0.011, -0.011], semi_axes_m: [0.004, 0.006, 0.003] }
  X_CR:
    translation: [0.005, 0.010, -0.015]
    rotation: !Rpy { deg: [11.46, -11.46, 5.73] }
  roi_xy_m: [[-0.023, -0.026], [0.017, -0.026], [0.017, 0.014], [-0.023, 0.014]]

multimodal_noisy:
  description: "Example 2: the blobs of Example 1 perturbed, with the paper's sensor noise (0.3 mm, 0.1 N)."
  probe: { radius_m: 0.009, resolution_hint_m: 0.001 }
  organ:
    generator: silicone_phantom
    base_modulus_Pa: 1.5e5
    features:
      - { kind: blob, modulus_Pa: 6.0e5, burial_depth_m: 0.0005, center_xy_m: [-0.011, 0.007], semi_axes_m: [0.0055, 0.0045, 0.003] }
      - { kind: blob, modulus_Pa: 7.0e5, burial_depth_m: 0.001, center_xy_m: [0.011, -0.006], semi_axes_m: [0.0055, 0.0045, 0.003] }
      - { kind: blob, modulus_Pa: 4.5e5, burial_depth_m: 0.0005, center_xy_m: [0.007, 0.012], semi_axes_m: [0.0045, 0.004, 0.0025] }
      - { kind: blob, modulus_Pa: 5.5e5, burial_depth_m: 0.001, center_xy_m: [-0.009, -0.012], semi_axes_m: [0.0045, 0.0055, 0.003] }
  X_CR:
    translation: [0.005, 0.010, -0.015]
    rotation: !Rpy { deg: [11.46, -11.46, 5.73] }
  roi_xy_m: [[-0.023, -0.026], [0.017, -0.026], [0.017, 0.014], [-0.023, 0.014]]
  sensor: { position_noise_m: 0.0003, force_noise_N: 0.1, seed: 2 }

silicone_artery:
  description: "Example 3: a mock artery (4 mm tube, 1 mm deep) across the silicone-like organ."
  probe: { radius_m: 0.009, resolution_hint_m: 0.001 }
  organ:
    generator: silicone_phantom
    base_modulus_Pa: 1.5e5
    features:
      - kind: tube
        modulus_Pa: 5.0e5
        burial_depth_m: 0.001
        radius_m: 0.002
        path_xy_m: [[-0.024, -0.014], [-0.008, -0.003], [0.006, 0.003], [0.024, 0.013]]
  X_CR:
    translation: [0.005, 0.010, -0.015]
    rotation: !Rpy { deg: [11.46, -11.46, 5.73] }
  roi_xy_m: [[-0.023, -0.026], [0.017, -0.026], [0.017, 0.014], [-0.023, 0.014]]

liver_inclusion:
  description: "Example 4: a triangular inclusion sutured into a liver-like lobe, a 7-vertex ROI, a 6.3 mm probe."
  probe: { radius_m: 0.0063, resolution_hint_m: 0.001 }
  organ:
    generator: liver_lobe
    base_modulus_Pa: 2.0e5
    features:
      - kind: prism
        modulus_Pa: 3.0e5
        burial_depth_m: 0.001
        thickness_m: 0.005
        polygon_xy_m: [[-0.009, -0.008], [0.010, -0.005], [-0.002, 0.010]]
  X_CR:
    translation: [0.005, 0.007, -0.013]
    rotation: !Rpy { deg: [11.45, -5.72, 8.59] }
  roi_xy_m: [[-0.025, -0.016], [-0.010, -0.026], [0.010, -0.024], [0.019, -0.008], [0.016, 0.012], [-0.003, 0.019], [-0.021, 0.010]]
  n_probes: 60
