name: six-hole plate with its top face
# The bundled six-hole plate (six_hole.yaml) with its top face declared: a probe resting on
# the face puts the sphere centre 3 mm (the sphere's radius) above the plane z = 0 of the
# plate frame, which moves with the plate's placement.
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
faces:
  top: {point: [0, 0, 0], normal: [0, 0, 1]}
