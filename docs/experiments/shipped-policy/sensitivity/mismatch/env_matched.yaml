episode:
  scenarios: [absent_then_appearing, leaving_cones, sharp_turn]
