"""Detection passes: a board found in every frame of recorded sequences, views kept.

Where things are:

- :mod:`~rig.detection.workers` — the one worker pool and the tasks it runs;
- :mod:`~rig.detection.stereo_pass` — two cameras paired by frame index;
  :mod:`~rig.detection.prescreen` and :mod:`~rig.detection.verification` — a long
  recording sampled, scanned, and only the chosen views verified;
- :mod:`~rig.detection.camera_pass` — one camera;
- :mod:`~rig.detection.stream_pass` — one camera's stamped stream alone, and
  :mod:`~rig.detection.synchronized` — two such streams put in time
  (:mod:`~rig.detection.stamp_pairing`: whether their stamps pair them);
- :mod:`~rig.detection.results` — what the passes return; :mod:`~rig.detection.usable`,
  :mod:`~rig.detection.selection`, :mod:`~rig.detection.view_design` — which views are
  usable and which are kept; :mod:`~rig.detection.drops` — the corners the detector
  dropped in the kept views and the rejected views, each with its reason;
  :mod:`~rig.detection.diagnostics` — what the errors say.

The passes read frames through :mod:`rig.io` (:mod:`rig.io.frames`, :mod:`rig.io.streams`,
the cache :mod:`rig.io.corner_cache`), and take a parsed :class:`rig.targets.boards.Board`
and resolved inputs: the board spec is parsed, and the inputs resolved, once, where the
pass is chosen (:func:`rig.pipeline.calibrate_rig`, :func:`rig.monocular.calibrate_camera_images`).
"""
