"""What the external contract fixes and more than one test checks."""

from __future__ import annotations

# The keys of summary.json, in the contract's order.
SPEC_KEYS = [
    "mission", "autopilot", "success", "collided", "reached_target", "arrival_error_m",
    "flight_time_s", "path_length_m", "vehicle_radius_m", "obstacles", "avoidance_episodes",
    "wall_time_s", "total_wall_time_s",
]
