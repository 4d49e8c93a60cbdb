"""orchardnav.teleop: a person flies the simulated drone in a window (``orchardnav sim fly``).

The window (`window`) shows the front camera, a top-down map, the yaw command and who is flying;
`devices` turns the keyboard and SDL joysticks (a gamepad, an RC transmitter in USB-joystick
mode) into `pilot.human.PilotInput`; `session` flies rows in real time and records them like any
simulated flight. Needs pygame-ce (``pip install 'orchardnav[teleop]'``), imported on first use.
"""
