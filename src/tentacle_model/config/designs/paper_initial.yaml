# The paper's initial design (Section IV-A), with the values it leaves out chosen here.
# Units: m, rad, N/m. Base frame: x along the straight chain, y to its left, z up.
meta:
  name: paper_initial
  source: "TentaMorph Sec. IV-A: R_F rows [0.005, 0.005, 0.005] and [0.005, 0.01, 0.02], l_pre 0, R_e 0.015 m"
  chosen_here: >-
    link_lengths 0.12 m each (the paper prints 0.8 m, but its goals lie within 0.33 m of the base:
    0.36 m of chain reaches them all with a bent chain); winch_radii 0.01 m (20 mm drum on an XM430
    horn); stiffness 300 N/m (latex extension cord); joint stops +-pi/2; winch travel +-2 pi.
flexion_radii: [[0.005, 0.005, 0.005], [0.005, 0.01, 0.02]]
winch_radii: [0.01, 0.01]
extension_radius: 0.015
pre_elongation: [0.0, 0.0, 0.0]
link_lengths: [0.12, 0.12, 0.12]
stiffness: 300.0
joint_limits: [[-1.5707963267948966, 1.5707963267948966], [-1.5707963267948966, 1.5707963267948966], [-1.5707963267948966, 1.5707963267948966]]
winch_limits: [[-6.283185307179586, 6.283185307179586], [-6.283185307179586, 6.283185307179586]]
