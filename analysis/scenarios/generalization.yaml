# The registration benchmark's organs (python -m analysis.registration_generalization):
# shapes from flat to strongly curved, each with its true pose drawn per
# seed (Drake's stochastic schema: each axis within +-6 mm and +-9 degrees
# of the nominal pose, about 10 mm and 15 degrees at most in all). Noise-
# free sensors here; the benchmark adds the paper's noise as a second
# condition. None of these organs or poses was used to tune the estimator.
# SI units, as in models/scenarios.yaml; paths relative to this file.
ellipsoid_r15:
  description: "A plain ellipsoid top, curvature radii 15 and 25 mm (a small, round organ)."
  probe: { radius_m: 0.009, resolution_hint_m: 0.001 }
  organ: { generator: ellipsoid_r15, base_modulus_Pa: 1.5e5 }
  X_CR:
    translation: !UniformVector { min: [-0.006, -0.006, -0.006], max: [0.006, 0.006, 0.006] }
    rotation: !Rpy { deg: !UniformVector { min: [-9, -9, -9], max: [9, 9, 9] } }
  roi_xy_m: [[-0.01, -0.01], [0.01, -0.01], [0.01, 0.01], [-0.01, 0.01]]
ellipsoid_r30:
  description: "A plain ellipsoid top, curvature radii 30 and 45 mm."
  probe: { radius_m: 0.009, resolution_hint_m: 0.001 }
  organ: { generator: ellipsoid_r30, base_modulus_Pa: 1.5e5 }
  X_CR:
    translation: !UniformVector { min: [-0.006, -0.006, -0.006], max: [0.006, 0.006, 0.006] }
    rotation: !Rpy { deg: !UniformVector { min: [-9, -9, -9], max: [9, 9, 9] } }
  roi_xy_m: [[-0.014, -0.014], [0.014, -0.014], [0.014, 0.014], [-0.014, 0.014]]
ellipsoid_r60:
  description: "A plain ellipsoid top, curvature radii 60 and 90 mm (nearly flat)."
  probe: { radius_m: 0.009, resolution_hint_m: 0.001 }
  organ: { generator: ellipsoid_r60, base_modulus_Pa: 1.5e5 }
  X_CR:
    translation: !UniformVector { min: [-0.006, -0.006, -0.006], max: [0.006, 0.006, 0.006] }
    rotation: !Rpy { deg: !UniformVector { min: [-9, -9, -9], max: [9, 9, 9] } }
  roi_xy_m: [[-0.018, -0.018], [0.018, -0.018], [0.018, 0.018], [-0.018, 0.018]]
bean:
  description: "A bent, dimpled bean: a concave side and flanks to about 70 degrees inside the ROI."
  probe: { radius_m: 0.009, resolution_hint_m: 0.001 }
  organ: { generator: bean, base_modulus_Pa: 1.5e5 }
  X_CR:
    translation: !UniformVector { min: [-0.006, -0.006, -0.006], max: [0.006, 0.006, 0.006] }
    rotation: !Rpy { deg: !UniformVector { min: [-9, -9, -9], max: [9, 9, 9] } }
  roi_xy_m: [[-0.02, -0.021], [0.02, -0.021], [0.02, 0.023], [-0.02, 0.023]]
silicone_phantom:
  description: "Example 2's organ and blobs (the phantom), its pose drawn around the paper's."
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
    translation: !UniformVector { min: [-0.001, 0.004, -0.021], max: [0.011, 0.016, -0.009] }
    rotation: !Rpy { deg: !UniformVector { min: [2.46, -20.46, -3.27], max: [20.46, -2.46, 14.73] } }
  roi_xy_m: [[-0.023, -0.026], [0.017, -0.026], [0.017, 0.014], [-0.023, 0.014]]
liver_lobe:
  description: "Example 4's liver lobe and inclusion, its pose drawn around Example 4's."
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
    translation: !UniformVector { min: [-0.001, 0.001, -0.019], max: [0.011, 0.013, -0.007] }
    rotation: !Rpy { deg: !UniformVector { min: [2.45, -14.72, -0.41], max: [20.45, 3.28, 17.59] } }
  roi_xy_m: [[-0.025, -0.016], [-0.010, -0.026], [0.010, -0.024], [0.019, -0.008], [0.016, 0.012], [-0.003, 0.019], [-0.021, 0.010]]
shared_liver:
  description: "The shared, externally made liver mesh (needs ../shared/data) with a tumour, its pose drawn."
  probe: { radius_m: 0.0063, resolution_hint_m: 0.001 }
  organ:
    generator: ""
    mesh_file: ../../../shared/data/organs/liver-smooth.obj
    mesh_scale: 0.0313
    mesh_transform:
      translation: [-0.0136, 0.015, -0.15851507]
      rotation: !Rpy { deg: [90, 0, 0] }
    base_modulus_Pa: 1.0e5
    features:
      - { kind: blob, modulus_Pa: 6.0e5, burial_depth_m: 0.001, center_xy_m: [0.003, 0.002], semi_axes_m: [0.006, 0.005, 0.003] }
  X_CR:
    translation: !UniformVector { min: [-0.001, 0.004, -0.021], max: [0.011, 0.016, -0.009] }
    rotation: !Rpy { deg: !UniformVector { min: [2.46, -20.46, -3.27], max: [20.46, -2.46, 14.73] } }
  roi_xy_m: [[-0.017, -0.021], [0.011, -0.021], [0.011, 0.007], [-0.017, 0.007]]
