# A fast ablation (well under a minute on 2 CPU cores), used by tests/eval/test_ablate.py:
#   mirrorstereo ablate --config configs/ablation/quick.yaml --out runs/ablation-quick
# Every matcher and post-processing on small held-out fast pairs and Motorcycle at a quarter of its size;
# no rig scenes (they need a calibration from rendered boards, a minute on first use).
matchers:
  - {name: sad, window_size_px: 7}
  - {name: ssd, window_size_px: 7}
  # the SGM the shipped RefineNet was trained on (configs/train/default.yaml): 3-way SGBM, one-pass check
  - {name: sgm, window_size_px: 5, lr_tolerance_px: .inf, sgm: {mode: sgbm_3way, disp12_max_diff: 1}}
  - {name: graphcut, window_size_px: 3, max_frames: 1}
post: [none, scanline, wls, refine_torch, refine_onnx, refine_int8]
datasets: [pairs, motorcycle]
data:
  pairs: {count: 2, size: [128, 96], max_disparity_px: 24, first_seed: 9000000}
  motorcycle: {factor: 4}
refine:
  model_dir: mirrorstereo/models/default
  fill: scanline
  threads: 2
figure_dataset: pairs
