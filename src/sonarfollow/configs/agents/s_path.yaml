# The analytic S-path follower (SPEC §3). Robot and motor parameters come from the env config
# (the controller is designed on the nominal model, not on an episode's randomised truth).
# Its free parameters are tuned on validation seeds (`sonarfollow tune-s-path --seeds 5 --write`,
# never the suite's); configs/agents/s_path_source.yaml keeps the source study's own choices.
# d_safe (the goal sits this far behind the leader) is the task's: reward.safety_distance_m of the env config
speed_gain_per_s: 3.0         # v = k_v · (d − d_safe), saturated
max_speed_m_s: 1.0            # v_max of the timing law (above the robot's ~0.75 m/s top: the duties saturate first)
max_yaw_rate_rad_s: 3.0       # cap on the path's commanded ω
path_gain: 1.0                # k of the cubic polynomial = path_gain · distance to the leader
bearing_margin_deg: 29.5      # accepted bearing beyond the half cone before "no detection"
single_echo_bearing_deg: 25.0 # one echo only: leader taken at this bearing to that side (0: SPEC, no detection)
hold_s: 0.9                   # keep the last estimate this long through a missing echo
search_point_m: [1.0, 1.0]    # reference point (forward, side) of the S-shaped search
search_speed_m_s: 0.4         # speed along the search path [m/s]; null: the env's reward.search_speed_m_s (0.25)
