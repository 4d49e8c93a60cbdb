"""Onto a drone: ONNX export of the neural controllers (`export`, their graphs in `graph`, int8
in `quantize`), processing time on every backend (`latency`), and flying over MAVLink: the
onboard loop (`onboard`: ``orchardnav fly``) with its watchdogs and take-over rules
(`watchdog`), each autopilot's modes and setpoints (`autopilot`), MAVLink's frames (`frames`),
the connection (`link`), the camera sources (`camera`), and the simulator as a PX4 vehicle
(`vehicle`: ``orchardnav sim serve``). The exported file flies as a controller through
`orchardnav.models.onnx_runtime`, below this package, so every flight path can fly it."""
