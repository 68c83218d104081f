# Parameters of classifier_node (ros2 run terrain_classifier classifier_node --ros-args --params-file ...)
terrain_classifier:
  ros__parameters:
    model_path: ""              # empty: the model shipped in models/
    min_confidence: 0.0         # below this probability the class is published as "unknown"
    switch_probability: 0.02    # terrain filter: prior that the terrain changes from one step to the next
    topics: [""]                # source=topic overrides, e.g. ["imu=/xsens/imu"]; empty: DyRET's topics
    qos_depth: 100              # sensor-data QoS (best effort) with this queue depth
    reliable: false             # true: reliable subscriptions (lossless replay tests)
    diagnostics_period: 1.0     # seconds between /diagnostics messages
    use_sim_time: false         # true when a bag is played with /clock
