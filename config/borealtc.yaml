# Settings for the BorealTC dataset (`terrain import borealtc`: robot husky_borealtc, the IMU at
# 100 Hz and the wheels at 6.5 Hz): config/vulpi.yaml's, whose frames are in seconds (0.64 s windows
# every 0.32 s: 64 and 32 samples at this rate, four frames in a 1.7 s window), with the bands
# scaled so that each spans the same Hertz (1.56 Hz, now up to 50 Hz) as on Vulpi's 50 Hz.
# Not chosen on BorealTC's data (it is not in this project's shared datasets): a rule carried over.
#   terrain evaluate DATA [--protocol partition]     (labels.yaml names the robot: this config)
base: vulpi.yaml
data:
  robot: husky_borealtc     # config/robots/husky_borealtc.yaml
net:
  bands: 32
