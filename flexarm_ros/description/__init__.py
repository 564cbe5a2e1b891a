"""The robot and motion description, the package's ground floor (no model, no ROS): the YAML
field reader (:mod:`.fields`), beams (:mod:`.sections`), the robot spec (:mod:`.spec`), motions
(:mod:`.motion`) and where the shipped files live (:mod:`.paths`)."""
