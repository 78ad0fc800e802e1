"""SEMM wrinkle rig for Blender: shape keys and age animate a learned wrinkle displacement map.

Thin glue over `semm_model`; `register()` / `unregister()` are what Blender (or a test) calls.
"""

from __future__ import annotations

_MODULES = ("properties", "operators", "bake", "bake_uv", "capture_import", "template_operator", "face_landmarks",
            "sketch_operators", "panel", "live")


_cli_handle = None


def register() -> None:
    import importlib

    import bpy

    global _cli_handle
    for name in _MODULES:
        importlib.import_module(f"{__name__}.{name}").register()
    from .cli import run
    _cli_handle = bpy.utils.register_cli_command("semm", run)  # blender -b FILE -c semm bake ...


def unregister() -> None:
    import importlib

    import bpy

    global _cli_handle
    if _cli_handle is not None:
        bpy.utils.unregister_cli_command(_cli_handle)
        _cli_handle = None
    for name in reversed(_MODULES):
        importlib.import_module(f"{__name__}.{name}").unregister()
