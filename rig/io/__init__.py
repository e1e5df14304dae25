"""Files and recorded inputs: atomic writes, rig files (OpenCV, ROS, JSON), correspondence
files, recorded sequences."""
