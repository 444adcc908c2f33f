# The shipped RefineNet: trains from scratch on 2 CPU cores in under 30 minutes (max_time guards it).
#   python -m train fit --config configs/train/default.yaml
# 2000 simulated 256 x 192 pairs (a quarter of them ray traced through the calibrated default rig and
# rectified, the rest fast layered pairs) and their SGM disparity are generated once into runs/cache
# (1.5 min with 2 processes, ~1.5 GB), then read from memory.
# The network is fully convolutional, so it runs at any view size afterwards. The shipped bundles are
# exported from last.ckpt with --margin auto (README).
seed_everything: 0
trainer:
  accelerator: cpu
  devices: 1
  strategy: auto
  max_epochs: 16  # 4000 steps, about 0.3 s each on 2 cores (a surface fit per sample): ~20 min, plus the data (~1.5 min, once)
  max_time: "00:00:29:00"  # a guard only: the run is decided by max_epochs (a time limit would not be reproducible)
  check_val_every_n_epoch: 2
  log_every_n_steps: 25
  default_root_dir: runs/default
  plugins:  # checkpoints are written to a temporary name and renamed: a kill never leaves half a file
    - class_path: mirrorstereo.refine.checkpoint_io.AtomicCheckpointIO
  logger:
    class_path: pytorch_lightning.loggers.TensorBoardLogger
    init_args:
      save_dir: runs/default
      name: refine
  callbacks:
    - class_path: pytorch_lightning.callbacks.ModelCheckpoint  # the best validation so far
      init_args:
        monitor: val/bad2  # what the ablation and the issue score (val EPE kept falling while bad-2 rose)
        mode: min
        save_top_k: 1
        filename: best-{epoch}-{step}
    - class_path: pytorch_lightning.callbacks.ModelCheckpoint  # the newest state, and last.ckpt beside it
      init_args:  # (Lightning 2.6 writes last.ckpt only when this callback saved: with a monitor, only on a new best)
        save_top_k: 1
        save_last: true
        filename: latest-{epoch}-{step}
    - class_path: pytorch_lightning.callbacks.EMAWeightAveraging
      init_args:
        decay: 0.998  # validation and checkpoints use the average: far less step-to-step noise
    - class_path: pytorch_lightning.callbacks.LearningRateMonitor
      init_args:
        logging_interval: step
model:
  net:
    class_path: mirrorstereo.refine.RefineNet
    init_args:
      channels: [16, 24, 32]
      context_dilations: [1, 2, 4]
      select: true
      error_input: true  # the photometric error of the initial disparity
      candidates: true   # choose among exact values (input, nearer neighbour, interpolation, regressed)
      stem_convs: 1      # the edge budget: 5.4 ms in onnxruntime at 320 x 240 on 2 cores, 7.7 ms with 2 and a 3 x 3 head
      head_kernel: 1
  optimizer:
    class_path: torch.optim.AdamW
    init_args:
      lr: 0.002
      weight_decay: 0.0001
  scheduler:
    class_path: torch.optim.lr_scheduler.CosineAnnealingLR
    init_args:
      T_max: 4000  # steps: 16 epochs x 250 batches
      eta_min: 0.00005
  hole_weight: 2.0
  beta_px: 1.0
  loss: smooth_l1
  keep_weight: 1.0
  keep_tolerance_px: 1.0
data:
  size: [256, 192]
  max_disparity_px: 64
  matcher:  # the edge SGM: OpenCV's 3-way SGBM with its own one-pass left-right check (4x faster than the
    # 5-direction SGBM and the two-pass check; Middlebury Motorcycle valid bad-2 5.7 % vs 5.2 %, density 95 vs 91 %)
    name: sgm
    max_disparity_px: 64
    window_size_px: 5
    lr_tolerance_px: .inf  # no second pass: disp12_max_diff checks inside SGBM
    sgm:
      mode: sgbm_3way
      disp12_max_diff: 1
  fill: scanline
  photometric: true
  rig: default
  rig_fraction: 0.25
  train_seed: 0
  train_pairs: 2000
  val_seed: 1000000
  val_pairs: 64
  batch_size: 8
  num_workers: 0
  cache_dir: runs/cache
  cache_workers: 2
