# The paper's two-link MRR robot (Table I). Units: SI, joint space.
# friction: B [Nm s/rad], Fc, Fs [Nm], Ftau [s^2/rad^2] (Table I prints "Nm"; in
# eq (4) it multiplies qd^2), g1 [1/Nm], g2 [1/Nm^2].
# Both joints turn about parallel vertical axes: the arm moves in a horizontal plane.
name: paper_two_link
modules:
  - id: 1
    name: base joint
    rotor_inertia: 1.68e-5   # I_m [kg m^2]
    gear_ratio: 101          # gamma [-]
    friction: {B: 0.12, Fc: 0.015, Fs: 0.0152, Ftau: 100.0, g1: 4.9, g2: 0.6}
    joint_axis: [0.0, 0.0, 1.0]
  - id: 2
    name: elbow joint
    rotor_inertia: 1.68e-5
    gear_ratio: 101
    friction: {B: 0.1, Fc: 0.0124, Fs: 0.0143, Ftau: 90.0, g1: 5.2, g2: 0.8}
    joint_axis: [0.0, 0.0, 1.0]
