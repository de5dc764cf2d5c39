name: mixed-prismatic
# A prismatic joint in the middle of a revolute chain, non-zero betas on every row, a tilted
# base and an off-axis tool; angles in radians.
units: {length: mm, angle: rad}
joints:
  - {name: r1, type: revolute, alpha: 0.0, a: 0.0, theta: 0.1, d: 250.0, beta: 0.01, limits: [-3.0, 3.0]}
  - {name: r2, type: revolute, alpha: -1.5707963267948966, a: 30.0, theta: -0.2, d: 5.0, beta: -0.02, limits: [-2.0, 2.0]}
  - {name: lift, type: prismatic, alpha: 1.5707963267948966, a: 10.0, theta: 0.3, d: 100.0, beta: 0.015, limits: [-50.0, 400.0]}
  - {name: r4, type: revolute, alpha: -1.5707963267948966, a: 0.0, theta: 0.0, d: 80.0, beta: 0.03, limits: [-3.0, 3.0]}
  - {name: r5, type: revolute, alpha: 1.5707963267948966, a: 2.0, theta: 0.05, d: 0.0, beta: -0.01, limits: [-2.0, 2.0]}
  - {name: r6, type: revolute, alpha: -1.5707963267948966, a: 0.0, theta: 0.0, d: 60.0, beta: 0.02, limits: [-6.0, 6.0]}
tool:
  xyz: [12.0, -7.0, 95.0]
  axis: [0.0, 0.6, 0.8]
base:
  xyz: [100.0, -50.0, 20.0]
  rpy: [0.1, -0.2, 0.3]
