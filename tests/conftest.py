"""Fixtures and settings every test folder needs: thread counts under xdist, Blender's user config kept out
of ~/.config, the template face's assets."""

import os
import tempfile

import pytest

# before any test imports bpy: keep Blender's user config out of ~/.config
os.environ.setdefault("BLENDER_USER_RESOURCES", tempfile.mkdtemp(prefix="semm_blender_user_"))
if os.environ.get("PYTEST_XDIST_WORKER"):  # one worker per core (pyproject's addopts): one thread each, set
    os.environ.setdefault("OMP_NUM_THREADS", "1")  # before torch loads, or the workers' threads fight
    os.environ.setdefault("MKL_NUM_THREADS", "1")
    os.environ.setdefault("SEMM_THREADS", "1")


@pytest.fixture(scope="session")
def template_assets():
    """The template face's asset folder; skips the test, naming the fetch command, when it is not there."""
    from semm_model.face.template_face import TemplateAssetsMissing, require_assets
    try:
        return require_assets()
    except TemplateAssetsMissing as exc:
        pytest.skip(str(exc))
