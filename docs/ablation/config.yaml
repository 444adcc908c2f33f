matchers:
- name: sad
  window_size_px: 9
  lr_tolerance_px: 1.0
  subpixel: true
  max_frames: null
  sgm: {p1: null, p2: null, disp12_max_diff: -1, pre_filter_cap: 63, uniqueness_ratio: 10,
    speckle_window_size: 100, speckle_range: 2, mode: sgbm, half_pixel_pass: false}
  graphcut: {smoothness: truncated_linear, smoothness_weight: 10.0, truncation_px: 4.0,
    data_truncation: 200.0, contrast_threshold: 8.0, iterations: 2, label_step_px: 1}
- name: ssd
  window_size_px: 9
  lr_tolerance_px: 1.0
  subpixel: true
  max_frames: null
  sgm: {p1: null, p2: null, disp12_max_diff: -1, pre_filter_cap: 63, uniqueness_ratio: 10,
    speckle_window_size: 100, speckle_range: 2, mode: sgbm, half_pixel_pass: false}
  graphcut: {smoothness: truncated_linear, smoothness_weight: 10.0, truncation_px: 4.0,
    data_truncation: 200.0, contrast_threshold: 8.0, iterations: 2, label_step_px: 1}
- name: sgm
  window_size_px: 5
  lr_tolerance_px: inf
  subpixel: true
  max_frames: null
  sgm: {p1: null, p2: null, disp12_max_diff: 1, pre_filter_cap: 63, uniqueness_ratio: 10,
    speckle_window_size: 100, speckle_range: 2, mode: sgbm_3way, half_pixel_pass: false}
  graphcut: {smoothness: truncated_linear, smoothness_weight: 10.0, truncation_px: 4.0,
    data_truncation: 200.0, contrast_threshold: 8.0, iterations: 2, label_step_px: 1}
- name: graphcut
  window_size_px: 3
  lr_tolerance_px: 1.0
  subpixel: true
  max_frames: 1
  sgm: {p1: null, p2: null, disp12_max_diff: -1, pre_filter_cap: 63, uniqueness_ratio: 10,
    speckle_window_size: 100, speckle_range: 2, mode: sgbm, half_pixel_pass: false}
  graphcut: {smoothness: truncated_linear, smoothness_weight: 10.0, truncation_px: 4.0,
    data_truncation: 200.0, contrast_threshold: 8.0, iterations: 2, label_step_px: 1}
post: [none, scanline, wls, refine_torch, refine_onnx, refine_int8]
datasets: [pairs, rig, motorcycle]
data:
  pairs:
    count: 12
    size: [320, 240]
    max_disparity_px: 48
    first_seed: 9000000
  rig: {count: 4, rig: default, first_seed: 9100000, near_mm: 400.0, supersample: 1,
    photometric: true}
  motorcycle: {factor: 2, max_disparity_px: null}
  folders: []
refine: {model_dir: mirrorstereo/models/default, fill: scanline, threads: 2}
depth_models:
  matcher: sgm
  bins_mm: [600.0, 750.0, 900.0, 1050.0, 1200.0]
figure_dataset: pairs
