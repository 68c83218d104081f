# Settings for the Vulpi dataset's Husky, imported with `terrain import vulpi` (BorealTC: config/borealtc.yaml, this file as its base):
#   terrain evaluate DATA --config config/vulpi.yaml [--protocol partition]
# A wheeled robot has no gait steps: the node and the grouped protocol cut fixed 1.7 s windows
# (config/robots/husky.yaml).
data:
  robot: husky              # config/robots/husky.yaml: /imu/data (Imu, 50 Hz) + /wheels (JointState, 15 Hz)
  sensors: all              # all | imu | wheels
  label_topic: /terrain/label
# segmentation: the robot file's (config/robots/husky.yaml: fixed 1.7 s windows, the published protocol)
net:
  cell: lstm                # chosen on inner 3-fold validation of the training folds (docs/results/choosing.md)
  hidden: 64
  layers: 1
  fc: 0                     # no FC layer: the head is linear on the state and the mean frame features (docs/config.md)
  dropout: 0.3
  deltas: true
  norm: train
  frontend: stft            # chosen on validation splits of the training folds (docs/results/choosing.md)
  window_s: 0.64            # 32 samples at Vulpi's 50 Hz
  hop_s: 0.32
  bands: 16
  dc: true                  # the DC bin's power (the frame's mean removed) as one more band; taken on inner validation folds with fit.refit_shifts (docs/results/choosing.md)
  pool: logmean             # the head also reads the log of the window's mean band powers (Welch's estimate); with fc 0 and dropout 0.3, chosen on inner validation folds (docs/results/choosing.md)
  prototypes: 512           # and scores them through an RBF kernel against 512 training windows (a learnt weight per window and class); with l2 0.0003, chosen on inner validation folds (docs/results/choosing.md)
  stats: true               # the step's statistics (mean, std, min, max, skewness, kurtosis per channel) beside the pool, learnt by the refit; with fit.retrain_all, chosen on inner validation folds (docs/results/choosing.md)
  nyquist: true             # the wheels' bands above their 7.5 Hz Nyquist (15 Hz, held on the 50 Hz clock: husky.yaml's rate_hz) left out; with fit.refit_cv_prototypes training, chosen on inner validation folds (docs/results/choosing.md)
  rocket: 0                 # no random-convolution features: this config's head is the kernel logistic refit (config/train.yaml, the default, takes them)
fit:
  lr: 0.005
  batch_size: 32
  l2: 0.0003
  max_epochs: 40
  patience: 15
  lr_drop_patience: 5
  lr_drop_factor: 0.2
  min_lr: 0.00005
  val_fraction: 0.1
  grad_clip: 1.0
  seed: 0
  threads: 0
  device: auto
  augment_gain: 0.0
  ensemble: 3               # LSTMs from seeds 0, 1, 2 merged into one (their mean logits); chosen on inner validation folds (docs/results/choosing.md)
  head_refit: true          # the linear + kernel head fitted again to convergence (L2 logistic regression, C by a grouped 3-fold); chosen on inner validation folds (docs/results/choosing.md)
  refit_inputs: kernel      # that refit as a kernel logistic regression (the raw similarities, the state at scale 0.01 beside them); chosen on inner validation folds (docs/results/choosing.md)
  refit_shifts: 3           # and each fixed window read again at 1/4, 1/2 and 3/4 into the next one of its run, as more rows of that refit; chosen on inner validation folds (docs/results/choosing.md)
  refit_cv_prototypes: training  # the refit's C folds score each held-out step without its own prototype (a new recording has none); with net.nyquist, chosen on inner validation folds (docs/results/choosing.md)
  retrain_all: true         # each network trained again on the training and validation steps, for the epochs early stopping chose; with net.stats, chosen on inner validation folds (docs/results/choosing.md)
  novelty_quantile: 0.95    # with novelty_threshold crossfit: about 5 % of a new recording's known-terrain steps may be flagged unknown
  novelty_threshold: crossfit  # the unknown threshold from every step's score under statistics fitted without its recording; validation (25 windows here) flagged 7.8 % of held-out runs' known windows, 23 % on one (inner folds, docs/estimate.md)
estimate:                   # how the node filters this model's windows into terrain/estimate (kept in the model file)
  switch_probability: 0.02  # with no unknown state: chosen on inner folds of Vulpi's training runs, held-out runs chained (benchmarks/estimate.py --real, docs/estimate.md); the simulated DyRET walks' 0.3 with it made 8.4 false changes per 100 windows
  unknown_state: false      # the crossfit flags come in runs on held-out Husky recordings of known terrains (up to 70 % of one inner fold's): the unknown state followed them
