# The Husky UGV of the Vulpi dataset: the IMU without orientation (50 Hz) and wheel
# velocity and motor current as JointState velocity/effort (15 Hz), fused on the IMU's clock.
# The wheel readings are 67 ms apart, so the staleness limit is 0.2 s.
robot: husky
sample_rate_hz: 50.0
clock: imu
staleness_s: 0.2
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
    rate_hz: 15.0           # held between messages on the IMU's 50 Hz clock (net.nyquist reads no band above 7.5 Hz)
subsets:
  imu: [ang_vel_x, ang_vel_y, ang_vel_z, lin_acc_x, lin_acc_y, lin_acc_z]
  wheels: [vel_left, vel_right, cur_left, cur_right]
segmentation:               # a wheeled robot has no gait steps: fixed windows, as the published protocol
  mode: fixed
  period_s: 1.7
  min_duration_s: 1.0
  max_duration_s: 2.0
  max_gap_s: 0.2
