"""The ROS 2 shell: the classifier node, the bag player, live runs and the demo."""
