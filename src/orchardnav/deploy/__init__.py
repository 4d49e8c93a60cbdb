"""Onto a drone: ONNX export of the neural controllers (`export`, their graphs in `graph`, int8
in `quantize`), processing time on every backend (`latency`), and the onboard loop's parts that
need no link: each autopilot's modes and setpoints (`autopilot`), the watchdogs and take-over
rules (`watchdog`). The exported file flies as a controller through
`orchardnav.models.onnx_runtime`, below this package, so every flight path can fly it."""
