# Tag map of the rig (tentacle_vision). Units: m, rad.
# Frames: base = the contract's frame at joint 1 (x along the straight chain, y left, z up to
# the camera); link j's frame: origin at joint j, x along link j. A tag's pose is the centre
# of its black square and the direction of its marker image's x axis (its right-hand side).
dictionary: DICT_APRILTAG_36h11
tag_size: 0.03          # side of the black square (the quiet zone around it is extra)
base_tag: {id: 0, pose: [-0.035, 0.0, 0.0]}   # in the base frame
link_tags:              # one per link, link 1 first; pose in that link's frame
  - {id: 1, pose: [0.06, 0.0, 0.0]}
  - {id: 2, pose: [0.06, 0.0, 0.0]}
  - {id: 3, pose: [0.06, 0.0, 0.0]}
checks:                 # a frame failing one of these publishes no joint state
  max_tilt: 0.5             # rad, tag normal (best IPPE_SQUARE pose) vs table normal
  max_fit_residual: 0.0015  # m, RMS of the corners on the table plane from a square of tag_size
  max_scale_error: 0.08     # relative, apparent vs configured tag size
  max_joint_gap: 0.012      # m, joint j from link j's tag vs the tip of link j-1
  joint_limit_margin: 0.15  # rad beyond the design's joint limits
  max_edge_rms: 0.15        # px, edge points of a tag from the straight line through them (< 0.05 when clean)
  min_contrast: 0.2         # its cells and quiet zone vs the marker it decoded as (0.4-0.7 when clean)
