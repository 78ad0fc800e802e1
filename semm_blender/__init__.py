"""SEMM wrinkle rig for Blender: shape keys and age animate a learned wrinkle displacement map.

Thin glue over `semm_model`; `register()` / `unregister()` are what Blender (or a test) calls.
"""

from __future__ import annotations

# Each concern is a logic module (`bake`) beside its operators (`bake_ops`); these are what register.
_MODULES = ("properties", "rig_ops", "bake_ops", "bake_uv_ops", "capture_ops", "template_ops", "landmarks_ops",
            "sketch_ops", "shader_rig_ops", "engine_export_ops", "panel", "live")


_cli_handle = None


def register(assets=None) -> None:
    """Register everything; `assets`: the template head's asset folder (the installed extension's
    `assets/anny`; default: `$SEMM_ASSETS/anny` or the checkout's `assets/anny`)."""
    import importlib

    import bpy

    from . import template
    global _cli_handle
    template.ASSETS = assets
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
