<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>terrain_classifier</name>
  <version>0.4.0</version>
  <description>Step-by-step terrain classification for the DyRET quadruped from its foot force sensors and IMU, with a stateful GRU (after Ahmadi et al., RA-L 2021); other robots through robot files.</description>
  <maintainer email="terrain-classifier@example.com">terrain_classifier developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>lifecycle_msgs</exec_depend>
  <!-- the node's messages: terrain_classifier_msgs/, in this repository -->
  <exec_depend>terrain_classifier_msgs</exec_depend>
  <!-- launch/classifier.launch.py -->
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <!-- the node and terrain replay (requirements-runtime.txt pins the versions used from PyPI) -->
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-rosbags-pip</exec_depend>
  <exec_depend>python3-safetensors-pip</exec_depend>
  <exec_depend>python3-pydantic</exec_depend>
  <exec_depend>python3-threadpoolctl</exec_depend>
  <!-- training and evaluation only (terrain train, evaluate, pretrain; requirements.txt): rosdep
       installs them with TERRAIN_CLASSIFIER_TRAINING=1 in its environment; the node never imports them -->
  <exec_depend condition="$TERRAIN_CLASSIFIER_TRAINING == 1">python3-pytorch-pip</exec_depend>
  <exec_depend condition="$TERRAIN_CLASSIFIER_TRAINING == 1">python3-sklearn</exec_depend>
  <exec_depend condition="$TERRAIN_CLASSIFIER_TRAINING == 1">python3-scipy</exec_depend>
  <exec_depend condition="$TERRAIN_CLASSIFIER_TRAINING == 1">python3-tqdm</exec_depend>
  <exec_depend condition="$TERRAIN_CLASSIFIER_TRAINING == 1">python3-matplotlib</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
