"""Blender extension entry point: hands `register` / `unregister` on to `semm_blender`.

Kept free of side effects: pytest imports the checkout itself as a package because of this file.
"""


def register():
    import os
    import sys

    here = os.path.dirname(os.path.abspath(__file__))
    if here not in sys.path:  # semm_blender and semm_model ship beside this file, imported by their own names
        sys.path.insert(0, here)
    import semm_blender

    semm_blender.register()


def unregister():
    import semm_blender

    semm_blender.unregister()
