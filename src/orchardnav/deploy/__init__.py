"""Onto a drone: ONNX export of the neural controllers (`export`), their graphs (`graph`) and
the processing-time benchmark across backends (`latency`)."""
