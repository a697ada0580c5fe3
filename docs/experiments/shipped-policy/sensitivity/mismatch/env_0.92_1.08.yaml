motor:
  side_constant_scale: [0.92, 1.08]
episode:
  scenarios: [absent_then_appearing, leaving_cones, sharp_turn]
