"""The report folder beside a calibration: pictures a person checks without a viewer.

``rig calibrate`` (stereo and ``--images``) writes ``<dir of the first --out>/report/`` by
default (``--report DIR``, ``--no-report``), in the same :class:`rig.io.atomic.OutputSet` as
the calibration's files: the per-view error chart (:mod:`rig.report.errors`), the residual
field and histogram per camera, the coverage picture with its verdict
(:mod:`rig.report.coverage`), the undistorted and the rectified previews
(:mod:`rig.report.previews`) and an ``index.html`` that shows them all
(:mod:`rig.report.html`); :mod:`rig.report.write` puts them together.  Figures are
matplotlib's, drawn on the Agg canvas (no display needed).
"""
