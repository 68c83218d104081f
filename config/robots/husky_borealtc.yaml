# The Husky A200 of the BorealTC dataset (`terrain import borealtc`): the same topics and channels as
# husky.yaml (Vulpi's Husky), recorded at other rates: the IMU at 100 Hz (the clock) and the wheel
# service at 6.5 Hz (readings 154 ms apart, so the staleness limit is 0.3 s).
robot: husky_borealtc
sample_rate_hz: 100.0
clock: imu
staleness_s: 0.3
sources:
  - name: imu
    topic: /imu/data
    msg_type: sensor_msgs/msg/Imu
    fields: [angular_velocity.x, angular_velocity.y, angular_velocity.z,
             linear_acceleration.x, linear_acceleration.y, linear_acceleration.z]
    channels: [ang_vel_x, ang_vel_y, ang_vel_z, lin_acc_x, lin_acc_y, lin_acc_z]
  - name: wheels
    topic: /wheels
    msg_type: sensor_msgs/msg/JointState   # read by index: velocity[0] is the left wheel
    fields: ["velocity[0]", "velocity[1]", "effort[0]", "effort[1]"]
    channels: [vel_left, vel_right, cur_left, cur_right]
    rate_hz: 6.5            # held between messages on the IMU's 100 Hz clock (net.nyquist reads no band above 3.25 Hz)
subsets:
  imu: [ang_vel_x, ang_vel_y, ang_vel_z, lin_acc_x, lin_acc_y, lin_acc_z]
  wheels: [vel_left, vel_right, cur_left, cur_right]
segmentation:               # fixed windows, as the published protocol
  mode: fixed
  period_s: 1.7
  min_duration_s: 1.0
  max_duration_s: 2.0
  max_gap_s: 0.2
