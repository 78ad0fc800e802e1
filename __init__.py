"""Blender extension entry point: hands `register` / `unregister` on to `semm_blender`.

The extension's wheel (`blender_manifest.toml`) installs `semm_blender` and `semm_model` beside Blender's
own Python packages, so they import by name with no path changes. Kept free of side effects: pytest imports
the checkout itself as a package because of this file.
"""


def register():
    from pathlib import Path

    import semm_blender

    semm_blender.register(assets=Path(__file__).parent / "assets" / "anny")


def unregister():
    import semm_blender

    semm_blender.unregister()
