# The full ablation (about 5-10 minutes on 2 CPU cores with a cached rig calibration; the first run on a
# machine adds about a minute for it):
#   mirrorstereo ablate --config configs/ablation/default.yaml --out runs/ablation
# Every matcher x post-processing on held-out fast pairs (seeds from 9 000 000), held-out rig pairs through
# the default rig (make_rig_pair, training's generator; seeds from 9 100 000; disparity scored on their
# trusted truth) and Middlebury Motorcycle at half size. The graph
# cut takes seconds per frame (tens on a rig view), so it runs on the first frame of each dataset only.
# A rerun into the same --out reuses every finished cell.
matchers:
  - {name: sad, window_size_px: 9}
  - {name: ssd, window_size_px: 9}
  # the SGM the shipped RefineNet was trained on (configs/train/default.yaml): 3-way SGBM, one-pass check
  - {name: sgm, window_size_px: 5, lr_tolerance_px: .inf, sgm: {mode: sgbm_3way, disp12_max_diff: 1}}
  - {name: graphcut, window_size_px: 3, max_frames: 1, graphcut: {label_step_px: 1}}
post: [none, scanline, wls, refine_torch, refine_onnx, refine_int8]
datasets: [pairs, rig, motorcycle]
data:
  pairs: {count: 12, size: [320, 240], max_disparity_px: 48, first_seed: 9000000}
  rig: {count: 4, rig: default, first_seed: 9100000, near_mm: 400.0, supersample: 1, photometric: true}
  motorcycle: {factor: 2}
  folders: []
refine:
  model_dir: mirrorstereo/models/default
  fill: scanline
  threads: 2
depth_models:
  matcher: sgm
  bins_mm: [600, 750, 900, 1050, 1200]
figure_dataset: pairs
