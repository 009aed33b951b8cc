"""Export side (PyTorch): the Part-HOE model, checkpoint loading, ONNX export, training."""
