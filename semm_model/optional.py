"""Libraries a runtime may lack (a stock Blender's Python has numpy only): each is imported on first use,
and a missing one stops the step with one sentence naming what to install, never an ImportError."""

from __future__ import annotations

import importlib
import sys

from .errors import SEMMError


class MissingLibrary(SEMMError):
    """A library this step needs is not installed; the message names the pip command that installs it."""


class OptionalModule:
    """A module imported on first attribute access (`cv2.GaussianBlur`), so importing ours never needs it."""

    def __init__(self, name: str, package: str, label: str):
        self._name, self._package, self._label, self._module = name, package, label, None

    def __getattr__(self, attr: str):
        if self._module is None:
            try:
                self._module = importlib.import_module(self._name)
            except ImportError:
                raise MissingLibrary(f"{self._label} is not installed in this Python, and this step needs it; install "
                                     f"it with `\"{sys.executable}\" -m pip install \"{self._package}\"`") from None
        return getattr(self._module, attr)


cv2 = OptionalModule("cv2", "opencv-python-headless<4.12", "OpenCV")
ndimage = OptionalModule("scipy.ndimage", "scipy", "SciPy")
spatial = OptionalModule("scipy.spatial", "scipy", "SciPy")
morphology = OptionalModule("skimage.morphology", "scikit-image", "scikit-image")
filters = OptionalModule("skimage.filters", "scikit-image", "scikit-image")
trimesh = OptionalModule("trimesh", "trimesh", "trimesh")
