name: seven-axis
# A 7-axis arm like a KUKA LBR iiwa (spherical shoulder and wrist), MDH, with small offsets
# so that no parameter is a special value.
units: {length: mm, angle: deg}
joints:
  - {name: a1, type: revolute, alpha: 0, a: 0, theta: 0, d: 340, limits: [-170, 170]}
  - {name: a2, type: revolute, alpha: -90, a: 0.5, theta: 1, d: 0, limits: [-120, 120]}
  - {name: a3, type: revolute, alpha: 90, a: 0, theta: 0, d: 400, limits: [-170, 170]}
  - {name: a4, type: revolute, alpha: 90, a: 1.5, theta: -2, d: 0, limits: [-120, 120]}
  - {name: a5, type: revolute, alpha: -90, a: 0, theta: 0, d: 400, limits: [-170, 170]}
  - {name: a6, type: revolute, alpha: -90, a: 0, theta: 0.5, d: 0, limits: [-120, 120]}
  - {name: a7, type: revolute, alpha: 90, a: 0, theta: 0, d: 126, limits: [-175, 175]}
tool:
  xyz: [5, -3, 150]
  axis: [0, 0, 1]
base:
  xyz: [10, 20, 30]
  rpy: [1, -2, 45]
