name: paper-p5r
# A robot like the seed paper's: a vertical prismatic lift (mm) under a 5R arm whose
# joints 2, 3, 4 turn about vertical axes (an arm like a SCARA with a two-axis wrist).
# Modified DH (Craig) with Hayati's beta on rows 1 to 3, where consecutive axes are parallel.
units: {length: mm, angle: deg}
joints:
  - {name: j1, type: prismatic, alpha: 0, a: 0, theta: 0, d: 0, beta: 0, limits: [0, 300]}
  - {name: j2, type: revolute, alpha: 0, a: 0, theta: 0, d: 0, beta: 0, limits: [-170, 170]}
  - {name: j3, type: revolute, alpha: 0, a: 300, theta: 0, d: 0, beta: 0, limits: [-150, 150]}
  - {name: j4, type: revolute, alpha: 0, a: 250, theta: 0, d: 0, limits: [-170, 170]}
  - {name: j5, type: revolute, alpha: 90, a: 0, theta: 90, d: 0, limits: [-170, 170]}
  - {name: j6, type: revolute, alpha: -90, a: 0, theta: 0, d: 60, limits: [-360, 360]}
tool:
  xyz: [0, 0, 100]
  axis: [0, 0, 1]
