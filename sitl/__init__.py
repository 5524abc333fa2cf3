"""The bundled SITL vehicle: the paper's quadcopter (Eq. 1-2, Table 1) behind a MAVLink autopilot.

- ``dynamics``   rigid body of Eq. (1), rotors of Eq. (2), motor lag, wind; fixed-step RK4.
- ``control``    the inner cascade the paper assumes: velocity/altitude PID -> Eq. (4) ->
                 attitude/rate PID -> U1..U4 -> motor speeds (inverse of Eq. 2).
- ``sensors``    position/attitude estimates and the 2-D range sensor ray-cast on the world.
- ``world``      cylinders, wind and the home point, from the world YAML.
- ``autopilot``  PX4 / ArduPilot personalities speaking MAVLink over UDP.
"""
