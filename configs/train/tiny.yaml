# A short CPU run of the whole training path (used by tests/train with cheaper overrides):
#   python -m train fit --config configs/train/tiny.yaml
# Tiny pairs and a tiny network; the data is generated once into runs/cache, then read from memory.
seed_everything: 0
trainer:
  accelerator: cpu
  devices: 1
  strategy: auto
  max_epochs: 40
  check_val_every_n_epoch: 5
  log_every_n_steps: 6
  enable_model_summary: false
  default_root_dir: runs/tiny
  plugins:  # checkpoints are written to a temporary name and renamed: a kill never leaves half a file
    - class_path: mirrorstereo.refine.checkpoint_io.AtomicCheckpointIO
  logger:
    class_path: pytorch_lightning.loggers.CSVLogger
    init_args:
      save_dir: runs/tiny
      name: refine
  callbacks:
    - class_path: pytorch_lightning.callbacks.ModelCheckpoint  # the best validation so far
      init_args:
        monitor: val/epe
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
        decay: 0.99
model:
  net:
    class_path: mirrorstereo.refine.RefineNet
    init_args:
      channels: [8, 16, 16]
      context_dilations: [1, 2]
      select: true
      error_input: false
  optimizer:
    class_path: torch.optim.AdamW
    init_args:
      lr: 0.003
      weight_decay: 0.0001
  hole_weight: 2.0
  loss: smooth_l1
  keep_weight: 1.0
data:
  size: [128, 96]
  max_disparity_px: 24
  matcher:
    name: sgm
    max_disparity_px: 24
    window_size_px: 5
  fill: scanline
  train_seed: 0
  train_pairs: 192
  val_seed: 1000000
  val_pairs: 16
  batch_size: 8
  num_workers: 0
  cache_dir: runs/cache
  cache_workers: 2
