"""Libraries a step outside the everyday runtime needs (turning a scan into a map: SciPy, trimesh; the
training wing: torch, SciPy, OpenCV, tqdm), which a stock Blender's Python lacks: each is imported on first
use (or checked, `require`), and a missing one stops the step with one sentence naming what to install,
never an ImportError. Everything else runs on numpy (`image_ops`, `png`)."""

from __future__ import annotations

import importlib
import importlib.util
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


fft = OptionalModule("scipy.fft", "scipy", "SciPy")
ndimage = OptionalModule("scipy.ndimage", "scipy", "SciPy")
sparse = OptionalModule("scipy.sparse", "scipy", "SciPy")
spatial = OptionalModule("scipy.spatial", "scipy", "SciPy")
trimesh = OptionalModule("trimesh", "trimesh", "trimesh")


def require(what: str, packages: dict[str, str]) -> None:
    """Stop with one sentence when a module of `packages` ({module: pip name}) does not import: `what` needs them."""
    missing = [pip for module, pip in packages.items() if importlib.util.find_spec(module) is None]
    if missing:
        raise MissingLibrary(f"{what} needs {', '.join(missing)}, which this Python lacks; install them with "
                             f"`\"{sys.executable}\" -m pip install {' '.join(repr(m) for m in missing)}`")
