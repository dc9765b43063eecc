# A point mass on a line that can hit a spring wall (state [position p, velocity v], input a
# force u). Forward Euler, time step 0.1 s, mass 1, wall stiffness 10 at p = 1:
#   free flight  p+ = p + 0.1 v,  v+ = v + 0.1 u
#   contact      v+ = v + 0.1 (u - 10 (p - 1)) = -p + v + 0.1 u + 1   (the offset c = [0, 1])
# The two cells split the domain |p| <= 3, |v| <= 6 at the wall, so together they cover it.
name: wall_contact
states: [p, v]                     # position (m) and velocity (m/s) of the mass; names for figures
inputs: [u]                        # the force (N)
modes:
  - A: [[1, 0.1], [0, 1]]          # free: contains the origin, so no offset
    B: [[0], [0.1]]
    cell: {lower: [-3, -6], upper: [1, 6]}
  - A: [[1, 0.1], [-1, 1]]         # in contact with the wall
    B: [[0], [0.1]]
    c: [0, 1]
    cell: {lower: [1, -6], upper: [3, 6]}
domain: {lower: [-3, -6], upper: [3, 6]}
costs:
  Q: [[1, 0], [0, 1]]
  R: [[1]]
