# A stiffer tube with twice the damping specified, a heavier tool off P, and a controller that
# answers 4 ms late. Format: docs/closed_loop.md.
description: paper arm, link 3 EI +10 %, GJ -10 %, damping x2, 2 kg 5 cm beyond P, 4 ms delay
flexible_links:
  "*": {EI: 1.10, GJ: 0.9, damping: 2.0}
payload: {frame: P, mass: 2.0, com: [0.05, 0.0, 0.0]}
n: 10
noise:
  joint_position: 1.0e-4
  joint_effort: 0.5
  end_point: 1.0e-4
  seed: 7
delay: 0.004
