"""How good a calibration is, as a user sees it: maps over the image.

- :mod:`rig.quality.uncertainty`: ``rig uncertainty`` — the 1σ of the projection of a point
  at a distance, through the full covariance (:mod:`calibration.projection_uncertainty`);
- :mod:`rig.quality.compare`: ``rig compare`` — the projection difference of two
  calibrations of one camera after the best-fitting rotation
  (:mod:`calibration.projection_diff`);
- :mod:`rig.quality.calibrations`: the cameras of a calibration file with their covariance
  and their views' coverage.
"""
