episode:
  scenarios: [leaving_cones]
