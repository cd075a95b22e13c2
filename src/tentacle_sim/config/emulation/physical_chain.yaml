# Non-idealities of the emulated rig's "physical" tendon chain (tentacle_sim.physical_chain).
# bus_emulator reads this file with -p physical_chain:=config/emulation/physical_chain.yaml and
# drives its servos' load (present current) and the true joint angles (true_joint_states) from it.
# Only the emulated rig uses it; no product node does.
#
# Units: SI (m, rad, N, N m). Every section has `enabled` (true/false); an omitted field keeps the
# default written here, an unknown section or field is an error naming it. Fields marked "one value
# or a list" take one number for every joint (tendon) or one per joint (tendon).
#
# Why these defaults (estimates from sources or from physics; the rig has not been measured):
#
# * capstan.friction_coefficient 0.15: a 180 deg wrap of braided Dyneema (UHMWPE) over a stainless
#   carabiner passed 60 % of the tension in a hanging-weight test (hwstock.org/rope/binerpulley),
#   e^(-mu*pi) = 0.6 -> mu = 0.16 (bending losses included); Dyneema on polished steel is lower
#   (0.05-0.1), a printed PLA pulley is rougher: 0.15 is mid-range.
# * capstan.base_wrap pi/2: the tendon turns 90 deg from the winch drum into the chain on a guide in
#   the base. capstan.joint_wrap 0: at theta_j = 0 the tendon lies straight along the links; the
#   model adds max(theta_j, 0), the angle over which the flexed joint lays it on its pulley.
# * joint_friction.torque 2e-3 N m: a printed joint on a 3 mm steel pin (r = 1.5 mm), dry PLA on
#   steel mu ~ 0.3, radial load ~ 5 N (band plus tendon forces across the joint):
#   0.3 * 5 N * 1.5 mm = 2.25e-3. With k = 300 N/m, R^e = 15 mm its dead band is
#   tau_f / (k R^e^2) = 0.03 rad.
# * tendon_stretch.axial_stiffness 10000 N (EA): a 0.4 mm UHMWPE (Dyneema) braid holds ~0.1 mm^2 of
#   fibre of ~100 GPa -> EA ~ 10 kN once its construction stretch is pulled out (the secant from its
#   breaking load, ~130 N at ~3.5 %, is ~3.7 kN: a new, unstretched line). Cross-check: with all these
#   defaults, open-loop commands on seeded builds of paper_initial (36 random commands in the lower
#   80 % of the winch range, 3 builds) end 17.6 mm from the model's tip on average, the paper's
#   measured open-loop end-effector error on its hardware (Table "sim-to-real hardware transfer":
#   17.5 mm; its joint error, 0.176 rad, includes the AR-tag tracking: ours is 0.06 rad).
#   tendon_stretch.base_length 0.10 m: drum to joint 1 inside the base; the rest of each tendon's
#   free length is the build's link lengths (k_t = EA / (0.10 + sum L) ~ 22 kN/m for paper_initial:
#   20 N stretches it ~0.9 mm).
# * nonlinear_band.rest_length 0.10 m: the design bounds take 30 mm of pre-elongation as ~30 %
#   strain (README, DesignBounds), i.e. a ~0.1 m band. nonlinear_band.mrs_exponent 0.38: the
#   Martin-Roth-Stiehler law F = k l0 (1/lam - 1/lam^2) exp(A (lam - 1/lam)), A = 0.38 for pure-gum
#   natural rubber (L. A. Wood, J. Res. NBS 82(1), 1977); k stays the small-strain stiffness and the
#   band is ~11 % softer than k*dl at 10 % strain, ~28 % at 30 %.
# * backlash.angle 0.25 deg = 0.004363 rad: ROBOTIS e-manual, X-series 430/540 specification
#   ("Backlash 15 arcmin (0.25 deg)"). backlash.drum_friction 2e-3 N m: holds a slack drum where it is
#   in the play; any tendon above tau_d / R^A = 0.2 N pulls the drum onto its unwinding flank.
# * profile_lag: the emulated servo's trapezoidal profile (servo.py), sized by the driver config's
#   profile_velocity_rad_s / profile_acceleration_rad_s2; off: the chain follows the servos' goals.

capstan:                      # tendon friction over the pulleys (capstan law, direction dependent)
  enabled: true
  friction_coefficient: 0.15  # mu, >= 0
  base_wrap: 1.5707963267948966  # rad, >= 0: wrap on the guide between the drum and joint 1
  joint_wrap: 0.0             # rad, >= 0, one value or a list (per joint): wrap at theta_j = 0

joint_friction:               # Coulomb friction of each joint (rate independent)
  enabled: true
  torque: 0.002               # N m, >= 0, one value or a list (per joint)

tendon_stretch:               # flexion tendons as springs (off: inextensible)
  enabled: true
  axial_stiffness: 10000.0    # N (EA), > 0, one value or a list (per tendon)
  base_length: 0.10           # m, > 0: free tendon length inside the base (drum to joint 1)

nonlinear_band:               # latex extension bands (off: the linear spring k of the design)
  enabled: true
  rest_length: 0.10           # m, > 0, one value or a list (per joint): unstretched free length
  mrs_exponent: 0.38          # >= 0: A of the Martin-Roth-Stiehler law (0: neo-Hookean-like 1/lam - 1/lam^2)

backlash:                     # gear play between the servo shaft and the winch drum
  enabled: true
  angle: 0.004363323129985824 # rad, >= 0: total play (0.25 deg)
  drum_friction: 0.002        # N m, > 0: holding friction of the drum inside the play

profile_lag:                  # the servo's profile following (bus emulator only)
  enabled: true
