"""The networks and their backends: the torch modules, configurations, checkpoint files, ONNX graphs."""
