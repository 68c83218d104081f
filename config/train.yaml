# The experiment's defaults: every key of every section (segmentation: the robot file's). A config file
# without a `base` is read over this one; any key can be overridden: --set section.key=value.
data:
  robot: dyret              # config/robots/dyret.yaml (4 feet + IMU, 100 Hz); a name there or a robot FILE
  sensors: all              # all | imu | force4 | force1, or a list of channel names
  label_topic: ""           # for bags that labels.yaml does not name; empty: the robot's own, /ROBOT/ground_truth/step (DyRET: /dyret/ground_truth/step)
# segmentation: the robot file's (config/robots/dyret.yaml: contact steps of the front-left foot);
# a segmentation section here overrides its keys, e.g. --set segmentation.on_threshold=20
net:
  cell: gru                 # gru | lstm
  hidden: 48
  layers: 1
  fc: 0                     # units of a fully connected tanh layer; 0: none, the head is linear (chosen on inner validation folds, docs/results/choosing.md)
  dropout: 0.3
  deltas: true              # also feed per-sample changes (helps the RNN see vibration frequency)
  norm: train               # train (training-set statistics) | causal_step (+ the step's running stats) | step (offline only)
  frontend: stft            # stft: the GRU reads log band powers of a frame every hop samples | none: every sample (the paper's)
  window_s: 0.64            # stft: seconds per frame (64 samples at DyRET's 100 Hz; chosen on validation splits of training folds, docs/results/choosing.md); scaled to any robot file's rate
  hop_s: 0.32               # stft: seconds between frames (32 samples at 100 Hz): the GRU advances once per hop
  bands: 16                 # stft: frequency bands per channel (equal width above DC), plus the frame's mean
  dc: false                 # stft: true: the DC bin's power (the frame's mean removed) as one more band; 99.71 against 99.74 % on inner folds, so not taken (docs/results/choosing.md)
  pool: logmean             # none | mean | logmean: the head also reads the log of the step's mean band powers (Welch's estimate; chosen on inner validation folds, docs/results/choosing.md)
  prototypes: 512           # and scores them through an RBF kernel against 512 training steps (the kernel block of the stacked refit, a linear SVM on the similarities; docs/results/choosing.md, 2026-12-25)
  stats: true               # the step's statistics (mean, std, min, max, skewness, kurtosis per channel) beside the pool, learnt by the refit
  rocket: 4000              # and about 4,000 random-convolution features (MiniRocket's kernels, causal: core/rocket.py), learnt by the refit (docs/results/choosing.md, 2026-12-25)
  rocket_span: 0            # set by training (the training steps' median length, in samples): 0 in a config
  nyquist: false            # true: no band above a slower source's Nyquist (a robot-file rate_hz); DyRET's sources all run at the fused 100 Hz
  predictor_hidden: 0        # > 0: a pretrained predictor GRU runs first (semi-supervised; terrain train --predictor sets it)
  predictor_layers: 1        # the predictor GRU's layers
fit:
  lr: 0.005
  batch_size: 64
  l2: 0.003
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
  ensemble: 1               # networks from seeds seed, seed + 1, ... merged into one (mean logits); 3 tied on inner folds at 3x the cost (docs/results/choosing.md)
  head_refit: true          # the head fitted again after training (learning/headfit.py)
  refit_inputs: stacked     # the kernel similarities by hinge loss and the random convolutions by ridge, mixed on grouped inner folds; the GRU's state not read (docs/results/choosing.md, 2026-12-25)
  refit_shifts: 0           # n more refit rows per step read into its back-to-back successor (needs head_refit; config/vulpi.yaml takes 3)
  refit_cv_prototypes: training  # the refit's folds score each held-out step without its own prototype (a new recording has none)
  retrain_all: false        # true: each network trained again on the training and validation steps for the epochs early stopping chose; a tie on inner folds, 99.74 both (docs/results/choosing.md)
  ft_lr_factor: 0.1         # FE+FT (semi-supervised): the fine-tuning learning rate as a fraction of lr
  novelty_quantile: 0.99    # a step whose novelty score is above this quantile is published `unknown` (core/novelty.py)
  novelty_inputs: auto      # what the score reads: the GRU's state and the step's mean frame features with the front-end
  novelty_threshold: validation  # the quantile of the validation split's scores (about 170 steps here); crossfit: of every step's, under statistics fitted without its recording (config/vulpi.yaml takes it, docs/estimate.md)
estimate:                   # how the node filters this model's steps into terrain/estimate (kept in the model file)
  switch_probability: 0.3   # prior that the terrain changes from one step to the next; with the unknown state below, chosen on simulated validation walks (benchmarks/estimate.py, docs/estimate.md)
  unknown_state: true       # the filter's `unknown` state, fed the novelty check's flags
  detection: 0.5            # P(flag | a terrain the model does not know)
