"""Blender fixtures for the tests of the add-on: bpy with the add-on registered and a small seeded model, the
bundled default model instead, and an empty scene."""

import pytest

from helpers import small_model


@pytest.fixture(scope="module")
def blender():
    """bpy with the add-on registered for one test module, the rig running on `small_model()`."""
    bpy = pytest.importorskip("bpy")
    import semm_blender
    from semm_blender import session
    semm_blender.register()
    session.set_model(small_model())
    yield bpy
    session.set_model(None)
    semm_blender.unregister()


@pytest.fixture(scope="module")
def default_model(blender):
    """The bundled default model instead of the small one, for the module (`usefixtures("default_model")`):
    figures that need its change (exactly 0 at rest, linear in the channels) and its look."""
    from semm_blender import session
    session.set_model(None)
    yield


@pytest.fixture
def empty_scene(blender):
    """An empty scene and an empty map cache for the test (`pytestmark = usefixtures("empty_scene")`)."""
    from semm_blender import session
    blender.ops.wm.read_homefile(use_empty=True)
    session.FIELD_CACHE.clear()
