"""The model session: the one detail model every rig uses this session, and the caches of what it made.

`FIELD_CACHE` holds a frame's field pixels, `CODE_CACHE` the decoded identity codes: both `MapCache`s, both
dropped when the model changes (`set_model`).
"""

from __future__ import annotations

import os
from pathlib import Path

from semm_model.maps.field_cache import MapCache


_model = None
FIELD_CACHE = MapCache()  # a frame's inputs -> its fields image's pixels
CODE_CACHE = MapCache(capacity=16)  # a code digest -> its DetailCode (or RigError); (digest, size) -> with detail


def interactive_threads() -> int:
    """Threads (torch or ONNX Runtime) for a host someone works in: half the cores, at most 4 (`SEMM_THREADS`
    overrides). Blender, its renders and other tools share the cores, and torch's default of every core runs
    many times slower as soon as one of them is busy (its threads wait on each other)."""
    try:
        return max(1, int(os.environ["SEMM_THREADS"]))
    except (KeyError, ValueError):
        return max(1, min(4, (os.cpu_count() or 2) // 2))


def model():
    """The detail model every rig uses: the bundled default, loaded once per session (on torch when it is
    installed, else on ONNX Runtime), unless `set_model` chose."""
    if _model is None:
        from semm_model import DetailModel
        set_model(DetailModel.load(threads=interactive_threads()))
    return _model


def set_model(detail_model) -> None:
    """Make `detail_model` (a DetailModel; None: the bundled default, on next use) the one every rig uses, with
    `interactive_threads()`; cached maps of the previous model are dropped."""
    global _model
    if detail_model is not None and detail_model.backend == "torch":
        import torch
        torch.set_num_threads(interactive_threads())
    _model = detail_model
    FIELD_CACHE.clear()
    CODE_CACHE.clear()


def model_id() -> str:
    """Which model makes the maps: its file (with size and time) or its description; for bake manifests."""
    info = model().info
    path = Path(info.get("path", ""))
    if path.is_file():
        st = path.stat()
        return f"{path.resolve()}:{st.st_size}:{st.st_mtime_ns}"
    return repr(sorted((k, str(v)) for k, v in info.items()))
