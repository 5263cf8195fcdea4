"""What runs on the gateway and in training alike, without torch: numpy, onnxruntime, pydantic.

The one CIR preprocessing (`preprocessing`, `background`), the model directory (`model_dir`,
`onnx_session`), the chart -> metres fit (`affine`), presence and the environment check
(`presence`, `environment`). Training (`pcc.models`) and serving (`pcc.gateway`) both import from
here; nothing here imports either of them.
"""
