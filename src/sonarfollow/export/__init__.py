"""int8 quantisation of the actor and its export as C arrays (and ONNX)."""
