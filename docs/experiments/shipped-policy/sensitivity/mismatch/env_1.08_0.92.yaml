motor:
  side_constant_scale: [1.08, 0.92]
episode:
  scenarios: [absent_then_appearing, leaving_cones, sharp_turn]
