# DyRET: four OptoForce feet (3-axis force, WrenchStamped) and the XSens IMU, fused at 100 Hz on the
# IMU's clock. A robot file is all the package knows of a robot: copy this one for yours, pass it as
# --robot FILE (train, evaluate, pretrain, import csv). Every key is checked when the file is read.
robot: dyret                # the name recorded in labels.yaml and in model files
sample_rate_hz: 100.0       # the fused sample rate: one sample per message of the clock source
clock: imu                  # the source whose messages set the sample times
staleness_s: 0.5            # a source's last reading is held this long (s; the clock's missed ticks too, with its last values); older is stale: the sample is dropped (counted; the node's degraded mode gives NaN for that source instead)
clock_fallbacks: [fl, fr, br, bl]   # the clock while the IMU is silent (the node's degraded mode; same 100 Hz)
sources:                    # in channel order; fields are message paths (a.b, name[i]), one channel each
  - name: fl
    topic: /dyret/sensor/contact/fl
    msg_type: geometry_msgs/msg/WrenchStamped
    fields: [wrench.force.x, wrench.force.y, wrench.force.z]
    channels: [fl_force_x, fl_force_y, fl_force_z]
  - name: fr
    topic: /dyret/sensor/contact/fr
    msg_type: geometry_msgs/msg/WrenchStamped
    fields: [wrench.force.x, wrench.force.y, wrench.force.z]
    channels: [fr_force_x, fr_force_y, fr_force_z]
  - name: br
    topic: /dyret/sensor/contact/br
    msg_type: geometry_msgs/msg/WrenchStamped
    fields: [wrench.force.x, wrench.force.y, wrench.force.z]
    channels: [br_force_x, br_force_y, br_force_z]
  - name: bl
    topic: /dyret/sensor/contact/bl
    msg_type: geometry_msgs/msg/WrenchStamped
    fields: [wrench.force.x, wrench.force.y, wrench.force.z]
    channels: [bl_force_x, bl_force_y, bl_force_z]
  - name: imu
    topic: /dyret/sensor/imu
    msg_type: sensor_msgs/msg/Imu
    fields: [orientation.x, orientation.y, orientation.z, orientation.w,
             angular_velocity.x, angular_velocity.y, angular_velocity.z,
             linear_acceleration.x, linear_acceleration.y, linear_acceleration.z]
    channels: [ori_x, ori_y, ori_z, ori_w, ang_vel_x, ang_vel_y, ang_vel_z, lin_acc_x, lin_acc_y, lin_acc_z]
subsets:                    # named channel lists for data.sensors / --sensors (all: every channel)
  imu: [ori_x, ori_y, ori_z, ori_w, ang_vel_x, ang_vel_y, ang_vel_z, lin_acc_x, lin_acc_y, lin_acc_z]
  force4: [fl_force_x, fl_force_y, fl_force_z, fr_force_x, fr_force_y, fr_force_z,
           br_force_x, br_force_y, br_force_z, bl_force_x, bl_force_y, bl_force_z]
  force1: [fl_force_x, fl_force_y, fl_force_z]
segmentation:               # the default step cutting (an experiment config's segmentation keys override it)
  mode: contact             # contact (touchdown of a reference foot) | fixed (windows of period_s)
  channel: fl_force_z       # the reference foot's normal force
  fallback_channels: [br_force_z, fr_force_z, bl_force_z]  # while fl is silent (degraded mode): br is its diagonal pair
  on_threshold: 15.0        # N: touchdown when the force rises above this...
  off_threshold: 6.0        # N: ...after it stayed below this for min_swing_s
  min_swing_s: 0.1
  min_duration_s: 1.5       # shorter steps are skipped (counted)
  max_duration_s: 12.0      # longer steps are skipped (counted)
  period_s: 2.0             # fixed mode only
  max_gap_s: 1.0            # a longer gap between samples inside a step skips the step (every source lost beyond the hold: benchmarks/degraded.py stall_all, docs/node.md)
