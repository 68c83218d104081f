# Parameters of classifier_node (ros2 run terrain_classifier classifier_node --ros-args --params-file ...);
# a managed (lifecycle) node that configures and activates itself unless started with --no-autostart.
# `/**` applies to the node under any namespace or name (`-r __ns:=/robot1`, launch/classifier.launch.py's
# namespace:=): a key `terrain_classifier` would match /terrain_classifier only, and a namespaced node
# would start on the defaults without a word. At run time (ros2 param set): min_confidence at once; what
# configure reads (model_path, properties_path, topics, switch_probability, degraded, silent_after_s,
# fusion_wait_s) in the unconfigured state only, qos_depth and reliable while not active (docs/node.md).
/**:
  ros__parameters:
    model_path: ""              # empty: the model shipped in models/
    properties_path: ""         # terrain properties table (config/terrain_properties.yaml); terrain/estimate carries their belief-weighted values
    min_confidence: 0.0         # below this probability the class is published as "unknown"
    switch_probability: -1.0    # terrain filter: prior that the terrain changes from one step to the next; -1: the model's (its training config's estimate section)
    topics: [""]                # source=topic overrides, e.g. ["imu=/xsens/imu"]; empty: the model robot's topics (DyRET: /dyret/sensor/...)
    qos_depth: 100              # sensor-data QoS (best effort) with this queue depth
    reliable: false             # true: reliable subscriptions (lossless replay tests)
    degraded: true              # a silent source: the model file's fallbacks classify, else "unknown" steps
    silent_after_s: 0.1         # a source missing this long in a step takes the models that need it out
    fusion_wait_s: 0.5          # s of stamps a sample waits for a late topic (and a silent one takes to be seen)
    diagnostics_period: 1.0     # seconds between /diagnostics messages
    discovery_retries: 3        # autostart: throwaway DDS participants while an input has no publisher
    discovery_retry_s: 0.3      # autostart: s to wait for every input's publisher, per look
    use_sim_time: false         # true when a bag is played with /clock
