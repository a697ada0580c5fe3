# The S-path follower with the source study's own choices (SPEC §2, §3), for comparison with the
# tuned default (configs/agents/s_path.yaml): `sonarfollow evaluate --agent s-path:configs/agents/s_path_source.yaml`
speed_gain_per_s: 3.0         # [estimate] the source gives the law, not its gain
max_speed_m_s: 0.55           # [estimate]
max_yaw_rate_rad_s: 3.0
path_gain: 1.0
bearing_margin_deg: 29.5      # the source's controller accepted targets up to ~37° bearing (7.5° half cone + 29.5°)
single_echo_bearing_deg: 0.0  # SPEC §3: one missing echo means no detection
hold_s: 0.0                   # no memory: a missing detection goes straight to the search
search_point_m: [1.0, 1.0]    # SPEC §3: the fixed reference point, 1 m forward and 1 m to the side
search_speed_m_s: null        # the env's reward.search_speed_m_s
