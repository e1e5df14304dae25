"""The application around :mod:`calibration` and :mod:`guidance`: recorded sequences, target
detection, the stereo rig and triangulation, files, synthetic rigs, rerun logging, the
pipeline and the ``rig`` command line."""
