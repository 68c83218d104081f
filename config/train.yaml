# Training settings for `terrain train` (every key can be overridden: --set section.key=value).
data:
  robot: dyret              # input spec: dyret (4 feet + IMU, 100 Hz) | husky (IMU + wheels, 50 Hz)
  sensors: all              # all | imu | force4 | force1, or a list of channel names
  label_topic: /dyret/ground_truth/step   # used for bags that labels.yaml does not name
segmentation:               # how steps are cut, online and offline alike
  mode: contact             # contact (touchdown of a reference foot) | fixed (windows of period_s)
  channel: fl_force_z       # the reference foot's normal force
  on_threshold: 15.0        # N: touchdown when the force rises above this...
  off_threshold: 6.0        # N: ...after it stayed below this for min_swing_s
  min_swing_s: 0.1
  min_duration_s: 1.5       # shorter steps are skipped (counted)
  max_duration_s: 12.0      # longer steps are skipped (counted)
  period_s: 2.0             # fixed mode only
  max_gap_s: 0.1            # a longer gap between samples inside a step skips the step
net:
  cell: gru                 # gru | lstm
  hidden: 48
  layers: 1
  fc: 32                    # units of the fully connected tanh layer; 0 for none
  dropout: 0.1
  deltas: true              # also feed per-sample changes (helps the RNN see vibration frequency)
  norm: train               # train (training-set statistics) | causal_step (+ the step's running stats) | step (offline only)
  frontend: stft            # stft: the GRU reads log band powers of a frame every hop samples | none: every sample (the paper's)
  window: 64                # stft: samples per frame (0.64 s; chosen on validation splits of training folds, README)
  hop: 32                   # stft: samples between frames: the GRU advances once per hop
  bands: 16                 # stft: frequency bands per channel (equal width above DC), plus the frame's mean
fit:
  lr: 0.005
  batch_size: 64
  l2: 0.0001
  max_epochs: 40
  patience: 15
  lr_drop_patience: 5
  lr_drop_factor: 0.2
  min_lr: 0.00005
  val_fraction: 0.2         # of the training recordings, grouped by bag
  grad_clip: 1.0
  seed: 0
  threads: 0
  device: auto              # auto (CUDA when present) | cpu | cuda
  augment_gain: 0.15        # sigma of a random log-normal gain per channel and example (0: off)
