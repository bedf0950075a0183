# A scenario of your own: the shared, externally made liver mesh (SOFA's
# liver-smooth.obj, LGPL-2.1, not in this repository) with a stiff tumour
# under a 28 x 28 mm region of its upper surface. Run it with
#   palpate run analysis/scenarios/shared_liver.yaml --fidelity quasistatic
# Paths are relative to this file; SI units, as in models/scenarios.yaml.
description: "The shared liver mesh (200 mm) with a buried tumour, the paper's Example 1-3 pose and protocol."
probe: { radius_m: 0.0063, resolution_hint_m: 0.001 }
organ:
  generator: ""
  mesh_file: ../../../shared/data/organs/liver-smooth.obj
  # The file's units are arbitrary (largest extent 6.39): x 0.0313 makes a
  # 200 mm liver. Its up is +y: turned +z up, and moved so that the organ
  # frame's origin is the surface point at the middle of the region probed.
  mesh_scale: 0.0313
  mesh_transform:
    translation: [-0.0136, 0.015, -0.15851507]
    rotation: !Rpy { deg: [90, 0, 0] }
  base_modulus_Pa: 1.0e5
  features:
    - { kind: blob, modulus_Pa: 6.0e5, burial_depth_m: 0.001, center_xy_m: [0.003, 0.002], semi_axes_m: [0.006, 0.005, 0.003] }
X_CR:
  translation: [0.005, 0.010, -0.015]
  rotation: !Rpy { deg: [11.46, -11.46, 5.73] }
roi_xy_m: [[-0.017, -0.021], [0.011, -0.021], [0.011, 0.007], [-0.017, 0.007]]
