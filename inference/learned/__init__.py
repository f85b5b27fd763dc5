"""The learned reconstruction: HMR and PIFu through ONNX, marching cubes, alignment."""
