"""The SITL's sensors: navigation messages from the true state, and the range sensor.

- ``nav``       LOCAL_POSITION_NED, ATTITUDE, GLOBAL_POSITION_INT, GPS_RAW_INT, HOME_POSITION,
                GPS_GLOBAL_ORIGIN from the vehicle's ENU truth, through ``geoavoid_mav.frames``.
- ``range``     the 2-D ray-cast of the range sensor against the world's cylinders.
- ``obstacle``  that ray-cast as OBSTACLE_DISTANCE (and DISTANCE_SENSOR) messages.
"""
