"""The stereo rig: cameras and extrinsics, triangulation with covariance, rectification."""
