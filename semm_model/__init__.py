"""SEMM detail model library: learned facial wrinkle maps driven by expression, age and wrinkle lines.

    from semm_model import DetailModel
    model = DetailModel.load()                       # the bundled default
    code = model.encode(displacement)                # once per identity
    frame = model.frame(code, expression, age=40)   # the code's own map plus the predicted change

Never imports bpy. Inference runs on torch or, with no torch installed, on ONNX Runtime (`DetailModel.load`'s
`backend`); torch loads only for the torch backend, training and evaluation.
"""

from .errors import BackendError, CheckpointError, DetailMapError, InputError, SEMMError

__version__ = "0.1.0"
__all__ = ["DetailModel", "DetailCode", "ModelConfig", "SEMMError", "BackendError", "CheckpointError",
           "DetailMapError", "InputError"]


def __getattr__(name: str):
    if name in ("DetailModel", "DetailCode"):
        from . import model
        return getattr(model, name)
    if name == "ModelConfig":
        from .net.config import ModelConfig
        return ModelConfig
    raise AttributeError(f"module 'semm_model' has no attribute {name!r}")
