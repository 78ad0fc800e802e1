"""SEMM wrinkle rig for Blender: shape keys and age animate a learned wrinkle displacement map.

Thin glue over `semm_model`; `register()` / `unregister()` are what Blender (or a test) calls.
"""

from __future__ import annotations

_MODULES = ("properties", "operators", "bake", "panel", "live")


def register() -> None:
    import importlib
    for name in _MODULES:
        importlib.import_module(f"{__name__}.{name}").register()


def unregister() -> None:
    import importlib
    for name in reversed(_MODULES):
        importlib.import_module(f"{__name__}.{name}").unregister()
