name: six-hole plate
# Six holes in two rows of three, 60 mm apart along x and 40 mm along y (plate frame).
# Both placements are reached by every bundled robot with many stylus orientations.
holes:
  1: [0, 0, 0]
  2: [60, 0, 0]
  3: [120, 0, 0]
  4: [0, 40, 0]
  5: [60, 40, 0]
  6: [120, 40, 0]
probe:
  sphere_diameter: 6.0
  hole_diameter: 4.0
  max_tilt: 40
placements:
  A: {xyz: [300, -200, 100], rpy: [0, 0, 30]}
  B: {xyz: [350, 50, 100], rpy: [-15, 0, 0]}
