"""ONNX graphs of a model's networks: `export` writes them (needs torch, once per model file) and
`OnnxNetworks` runs them with ONNX Runtime and numpy alone, so the model runs where torch cannot be
installed, e.g. inside Blender.

A model's graphs live in one folder, by default `<model file stem>.onnx/` beside the model file
(`semm_model/weights/default.onnx/` for the bundled default; `scripts/setup.sh` exports it):

- `encoder.onnx` (E), `expression.onnx` (T_exp), `age.onnx` (T_age), and `generator.onnx` (G), whose
  fixed noise maps are inputs `noise_00`.. so that `DetailModel.set_noise` works on this backend too;
- `arrays.npz`: the model's noise maps and its change model, if it has one;
- `model.json`: the config, the model's info and the SHA-256 of the model file they were exported from,
  so that graphs older than their model file are refused instead of silently giving other maps.
"""

from __future__ import annotations

import json
import os
import shutil
import warnings
import zipfile
from pathlib import Path

import numpy as np

from ..change_model import PREFIX as CHANGE_PREFIX
from .config import ModelConfig
from ..errors import BackendError, CheckpointError, InputError
from ..io.map_files import file_sha256

FORMAT = "semm-onnx-graphs"
FORMAT_VERSION = 2  # 2: model.json holds a SHA-256 of every file it loads
MAX_ARRAY_BYTES = 1 << 28  # arrays.npz inflates to at most 256 MiB (noise maps and change model: ~30 MB)
OPSET = 17
GRAPHS = {  # name -> (inputs, outputs); the generator's noise inputs are added per model
    "encoder": (["x"], ["structure", "texture"]),
    "expression": (["structure", "condition"], ["new_structure"]),
    "age": (["structure", "texture", "age"], ["new_structure", "new_texture"]),
    "generator": (["structure", "texture"], ["maps"]),
}
EXPORT_COMMAND = "python scripts/build/export_onnx.py"


def folder_for(path: str | os.PathLike) -> Path:
    """Where a model's graphs are: `path` itself when it is a folder, else `<stem>.onnx/` beside the file."""
    path = Path(path)
    return path if path.is_dir() else path.with_suffix(".onnx")


def noise_names(count: int) -> list[str]:
    return [f"noise_{i:02d}" for i in range(count)]


# ----------------------------------------------------------------------------- export (torch)

def export(model, folder: str | os.PathLike | None = None) -> Path:
    """Write the graphs of a torch-backend `DetailModel`, with its current noise and change model, into
    `folder` (default: `folder_for` its model file), replacing what was there; returns the folder."""
    import torch
    from torch import nn

    if model.net is None:
        raise BackendError("exporting ONNX graphs needs the torch model; load it with backend='torch'")
    source = model.info.get("path")
    if folder is None:
        if source is None:
            raise InputError("this model was not loaded from a file: pass the folder to write its graphs to")
        folder = folder_for(source)
    folder = Path(folder)
    net, cfg, noise = model.net, model.config, model.noise_maps

    class Generator(nn.Module):
        """G with its noise maps as inputs instead of fixed attributes."""

        def __init__(self):
            super().__init__()
            self.G = net.G

        def forward(self, structure, texture, *maps):
            for layer, m in zip(self.G.noise_layers(), maps):
                layer.fixed_noise = m
            return self.G(structure, texture)

    g = torch.Generator().manual_seed(0)
    s = torch.randn(1, cfg.structure_channels, cfg.structure_size, cfg.structure_size, generator=g)
    t = torch.randn(1, cfg.texture_dim, generator=g)
    examples = {
        "encoder": (net.E, (torch.randn(1, cfg.image_channels, cfg.size, cfg.size, generator=g),)),
        "expression": (net.TExp, (s, torch.rand(1, cfg.num_expression, generator=g))),
        "age": (net.TAge, (s, t, torch.rand(1, generator=g))),
        "generator": (Generator(), (s, t, *(torch.from_numpy(m) for m in noise))),
    }
    tmp = folder.with_name(f".{folder.name}.tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    try:
        with torch.no_grad(), warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the TorchScript exporter's notes on constant folding
            for name, (module, args) in examples.items():
                inputs, outputs = GRAPHS[name]
                if name == "generator":
                    inputs = inputs + noise_names(len(noise))
                torch.onnx.export(module, args, str(tmp / f"{name}.onnx"), input_names=inputs,
                                  output_names=outputs, opset_version=OPSET, dynamo=False)
    finally:
        model.set_noise(noise)  # the generator wrapper replaced the layers' noise tensors
    arrays = dict(zip(noise_names(len(noise)), noise))
    if model.change_model is not None:
        arrays.update(model.change_model.to_tensors())
    np.savez(tmp / "arrays.npz", **arrays)
    files = {f.name: file_sha256(f) for f in sorted(tmp.iterdir())}
    info = {k: v for k, v in model.info.items() if k != "path"}
    meta = {"format": FORMAT, "format_version": FORMAT_VERSION, "config": cfg.to_dict(), "info": info,
            "source": None if source is None else Path(source).name,
            "source_sha256": None if source is None else file_sha256(source),
            "opset": OPSET, "torch": torch.__version__, "files": files}
    (tmp / "model.json").write_text(json.dumps(meta, indent=2) + "\n")
    shutil.rmtree(folder, ignore_errors=True)
    os.replace(tmp, folder)
    return folder


# ----------------------------------------------------------------------------- inference (ONNX Runtime)

def _check_array_sizes(path: Path) -> None:
    """ValueError unless the arrays in `path` inflate to at most MAX_ARRAY_BYTES, by the zip's sizes and by each
    `.npy` header's own shape (read before any array is: a header may claim 10^12 floats in a few bytes)."""
    total = 0
    with zipfile.ZipFile(path) as z:
        if sum(i.file_size for i in z.infolist()) > MAX_ARRAY_BYTES:
            raise ValueError(f"arrays.npz would inflate past {MAX_ARRAY_BYTES >> 20} MiB")
        for info in z.infolist():
            with z.open(info) as f:
                version = np.lib.format.read_magic(f)
                read = {(1, 0): np.lib.format.read_array_header_1_0, (2, 0): np.lib.format.read_array_header_2_0}
                if version not in read:
                    raise ValueError(f"{info.filename} is a .npy file of version {version}")
                shape, _, dtype = read[version](f)
            if dtype.hasobject:
                raise ValueError(f"{info.filename} holds Python objects, not numbers")
            total += int(np.prod(shape, dtype=object)) * dtype.itemsize
            if total > MAX_ARRAY_BYTES:
                raise ValueError(f"{info.filename}'s header claims shape {shape}: arrays.npz would inflate past "
                                 f"{MAX_ARRAY_BYTES >> 20} MiB")


class OnnxNetworks:
    """E, G, T_exp and T_age as ONNX Runtime sessions on numpy arrays (batch 1): `DetailModel`'s onnx
    backend. Reads a folder written by `export`; `source`, the model file, is checked against it."""

    backend = "onnx"

    def __init__(self, folder: str | os.PathLike, source: str | os.PathLike | None = None,
                 threads: int | None = None):
        folder = Path(folder)
        about = f"the model file {source}" if source is not None else "the model"
        redo = f"export them with `{EXPORT_COMMAND} {source or 'MODEL_FILE'} --out {folder}` where torch is installed"
        meta_file = folder / "model.json"
        if not meta_file.is_file():
            raise CheckpointError(f"no ONNX graphs for {about} in {folder}; {redo}")
        try:
            meta = json.loads(meta_file.read_text())
            if meta.get("format") != FORMAT or meta.get("format_version") != FORMAT_VERSION:
                raise ValueError(f"format {meta.get('format')!r} version {meta.get('format_version')!r}")
            self.cfg = ModelConfig.from_dict(meta["config"])
            self.info = dict(meta["info"])
            files = dict(meta["files"])
            for name in [f"{g}.onnx" for g in GRAPHS] + ["arrays.npz"]:  # everything loaded is checked
                if files.get(name) != file_sha256(folder / name):
                    raise CheckpointError(f"{folder / name} does not match its checksum in model.json: the file is "
                                          f"corrupt or was changed; {redo}")
            _check_array_sizes(folder / "arrays.npz")
            with np.load(folder / "arrays.npz", allow_pickle=False) as npz:
                arrays = {k: npz[k] for k in npz.files}
        except (OSError, ValueError, KeyError, TypeError, AttributeError, InputError, zipfile.BadZipFile) as exc:
            raise CheckpointError(f"{folder}: not a readable ONNX graphs folder ({exc}); {redo}") from None
        if source is not None and meta.get("source_sha256") != file_sha256(source):
            raise CheckpointError(f"the ONNX graphs in {folder} were exported from another version of {source}; "
                                  f"{redo}")
        names = noise_names(2 * (len(self.cfg.generator_head_channels) + len(self.cfg.generator_up_channels)))
        if any(n not in arrays for n in names):
            raise CheckpointError(f"{folder}: arrays.npz lacks the generator's noise maps; {redo}")
        self.noise = [arrays[n] for n in names]
        self.change = {k: v for k, v in arrays.items() if k.startswith(CHANGE_PREFIX)}
        self._sessions = self._open(folder, threads, redo)
        self._noise_feed: dict[str, np.ndarray] = {}

    @staticmethod
    def _open(folder: Path, threads: int | None, redo: str) -> dict:
        try:
            import onnxruntime as ort
            from onnxruntime.capi.onnxruntime_pybind11_state import Fail, InvalidProtobuf, NoSuchFile
        except ImportError:
            raise BackendError("the onnx backend needs ONNX Runtime: `pip install onnxruntime` into this "
                               "Python (Blender's own, for the extension)") from None
        options = ort.SessionOptions()
        options.log_severity_level = 3  # errors only: the exporter's unused initialisers are no news
        if threads:
            options.intra_op_num_threads, options.inter_op_num_threads = int(threads), 1
        sessions = {}
        for name in GRAPHS:
            file = folder / f"{name}.onnx"
            try:
                sessions[name] = ort.InferenceSession(str(file), options, providers=["CPUExecutionProvider"])
            except (Fail, InvalidProtobuf, NoSuchFile) as exc:
                raise CheckpointError(f"{file}: not a readable ONNX graph ({str(exc).strip()[:200]}); "
                                      f"{redo}") from None
        return sessions

    def set_noise(self, maps: list[np.ndarray]) -> None:
        self._noise_feed = dict(zip(noise_names(len(maps)), maps))

    def encode(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        structure, texture = self._sessions["encoder"].run(None, {"x": x})
        return structure, texture

    def expression(self, structure: np.ndarray, condition: np.ndarray) -> np.ndarray:
        return self._sessions["expression"].run(None, {"structure": structure, "condition": condition})[0]

    def age(self, structure: np.ndarray, texture: np.ndarray, age: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        structure, texture = self._sessions["age"].run(None, {"structure": structure, "texture": texture,
                                                              "age": age})
        return structure, texture

    def generate(self, structure: np.ndarray, texture: np.ndarray) -> np.ndarray:
        feed = {"structure": structure, "texture": texture, **self._noise_feed}
        return self._sessions["generator"].run(None, feed)[0][0]
