# A run of ptp-drake simulate (written by simulate as run.yaml; ptp-drake simulate --config docs/run.yaml --out DIR)
scenario:
  name: misaligned
  period: 0.04
  duration: 30.0
  gain: 0.12
  depth: 0.6
  initial_distance: 1.05
  initial_tilt_deg: [-25.0, 15.0]
  intrinsics:
    fku: 1024.0963855421687
    fkv: 1024.0963855421687
    u0: 391.0
    v0: 291.0
    width: 782
    height: 582
  intrinsics_error: [1.0, 1.0, 0.0, 0.0]
  cross:
    baseline: 0.15
    translation: [0.04, 0.1, 0.09]
    rpy_deg: [-15.0, 9.0, 12.0]
    direction_errors_deg: []
  pixel_noise_std: 0.5
  image_bounds: false
  seed: 0
  convergence_ratio: 0.1
  faults:
    latency_frames: 0
    drop_rate: 0.0
  sensing:
    panel_size: [2.0, 2.0]
    panel_center: [0.0, 0.0]
    panel_gray: 0.25
    panel_texture: ''
    beam_diameter: 0.006
    channel: red
    blur_sigma_px: 0.8
    ambient: 0.05
    exposure: 1.0
    saturation: 1.0
    noise_std: 0.01
    shot_noise: 0.01
    distractor: []
    occluder: []
    min_area_px: 3
    max_area_px: 2000
    threshold_sigmas: 6.0
    min_contrast: 0.03
    max_elongation: 3.0
    epipolar_tolerance_px: 20.0
    depth_range: [0.2, 2.5]
    plane_tolerance_px: 3.0
    spot_timeout: 0.2
features: corrected
law: constant
plant: camera
arm_mode: kinematic
arm:
  panel_xyz: [0.4, 0.1, -0.55]
  panel_rpy_deg: [0.0, 0.0, 0.0]
  panel_size: [0.8, 0.8, 0.02]
  q_nominal: [0.0, -1.3, 1.6, -1.9, -1.5708, 0.0]
  limits: true
  on_limit: stop
  urdf: ''
  base_frame: base_link
  camera_frame: camera_link
sensing: analytic
sensor: ''
desired: image
save_frames: 0
