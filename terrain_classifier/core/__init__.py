"""The ROS-free runtime core: inputs, fusion, segmentation, the model file and streaming inference.

The node and `terrain replay` run only this (plus the bag reader for replay), so a bag replayed
offline gives the answers the node gave.
"""
