"""The mission on top of a calibrated, registered rig: the closed loop that measures and
closes the gap between the tool tip and a target (:mod:`~rig.mission.closed_loop`,
:mod:`~rig.mission.loop`), the predicted accuracy of the tool tip
(:mod:`~rig.mission.accuracy`) and its map over the workspace
(:mod:`~rig.mission.accuracy_map`)."""
