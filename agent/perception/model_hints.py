"""What a message says to do about a model file that is missing or unusable, by model. Apart from the model
loader so that `gope config check` names them without importing onnxruntime."""

# What to do about a model file that is missing or unusable, by model: only the OCR models are fetchable, and
# their cache is verified before use, so an OCR model that is missing is one a config key points at.
OCR_MODEL_HINT = "fix the path, or remove the key to use the OCR models `gope models fetch` caches"
NOT_FETCHABLE = "not fetchable — supply your own ONNX model"
DEPTH_MODEL_HINT = f"{NOT_FETCHABLE} or set depth.source: geometric"
NORMAL_MODEL_HINT = f"{NOT_FETCHABLE} or set perception.normal_source: fit"
EMBEDDING_MODEL_HINT = f"{NOT_FETCHABLE} or remove perception.embedding_model"
