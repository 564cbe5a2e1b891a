# The spec itself, measured: only the sensors' noise of issue 21 (a control case: what the
# loop does when the model is right). Format: docs/closed_loop.md.
description: paper arm as specified, with sensor noise only
noise:
  joint_position: 1.0e-4
  joint_effort: 0.5
  end_point: 1.0e-4
  seed: 1
