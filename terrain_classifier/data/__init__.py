"""Data: rosbag2 read/write, bags -> labelled examples, the DyRET simulator, dataset importers."""
