"""Model files: the project's own (safetensors + JSON config) and official SEMM `.pth` state dicts.

Official checkpoints are read with `torch.load(weights_only=True)`, so a file from the internet can never
run code; their architecture is inferred from the parameter shapes.
"""

from __future__ import annotations

import json
import os
import pickle
from dataclasses import replace
from pathlib import Path

import torch
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file

from .config import CONFIGS, ModelConfig
from ..errors import CheckpointError, InputError
from ..io.map_files import atomic_path, atomic_write, file_sha256

FORMAT = "semm-detail-model"
FORMAT_VERSION = 1
INFERENCE_PREFIXES = ("E.", "G.", "TExp.", "TAge.")


def config_path(weights: Path) -> Path:
    """The JSON config that sits beside a safetensors weights file."""
    return Path(weights).with_suffix(".json")


def save_checkpoint(path: str | os.PathLike, state: dict[str, torch.Tensor], config: ModelConfig,
                    info: dict | None = None) -> Path:
    """Write `path` (.safetensors) and its JSON config beside it; both atomically."""

    path = Path(path)
    if path.suffix != ".safetensors":
        raise CheckpointError(f"{path}: model files are saved as .safetensors")
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path, ".tmp") as tmp:
        save_file({k: v.detach().contiguous().cpu() for k, v in state.items()}, tmp, metadata={"format": FORMAT})
        meta = {"format": FORMAT, "format_version": FORMAT_VERSION, "config": config.to_dict(), **(info or {}),
                "weights_sha256": file_sha256(tmp)}
    atomic_write(config_path(path), (json.dumps(meta, indent=2) + "\n").encode())
    return path


def load_checkpoint(path: str | os.PathLike) -> tuple[ModelConfig, dict[str, torch.Tensor], dict]:
    """Read a model file of either kind -> (config, state dict, metadata). Raises CheckpointError."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"model file not found: {path}")
    if path.stat().st_size == 0:
        raise CheckpointError(f"{path}: the file is empty (an interrupted download?)")
    if path.suffix == ".safetensors":
        return _load_safetensors(path)
    return _load_official(path)


def _load_safetensors(path: Path):
    """Our format: the config beside the weights, whose SHA-256 (when the config records it, as every file
    saved since it does) must match, so a flipped bit anywhere in the weights or change model is refused."""
    cfg_file = config_path(path)
    if not cfg_file.is_file():
        raise CheckpointError(f"{path}: its config {cfg_file.name} is missing; keep the .json beside the weights")
    try:
        meta = json.loads(cfg_file.read_text())
        if meta.get("format") != FORMAT:
            raise ValueError(f"format is {meta.get('format')!r}, expected {FORMAT!r}")
        config = ModelConfig.from_dict(meta["config"])
    except (ValueError, KeyError, TypeError, AttributeError, InputError) as exc:
        raise CheckpointError(f"{cfg_file}: not a valid model config ({exc})") from None
    if "weights_sha256" in meta and meta["weights_sha256"] != file_sha256(path):
        raise CheckpointError(f"{path} does not match the checksum in {cfg_file.name}: the file is truncated, "
                              "corrupt or was changed; download, copy or train it again")
    try:
        state = load_file(str(path))
    except (SafetensorError, OSError, ValueError) as exc:
        raise CheckpointError(f"{path}: not a readable safetensors file, truncated or corrupt ({exc})") from None
    return config, state, meta


def _load_official(path: Path):
    try:
        state = torch.load(str(path), map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as exc:
        raise CheckpointError(
            f"{path}: refused to load: the file holds more than plain tensors and could run code when "
            f"opened ({str(exc).splitlines()[0]}). Only use model files from sources you trust, and "
            "ask for a plain state dict"
        ) from None
    except Exception as exc:  # torch's legacy reader fails on other files with any kind (KeyError for text)
        raise CheckpointError(f"{path}: not a readable PyTorch checkpoint, truncated or corrupt "
                              f"({type(exc).__name__}: {exc})") from None
    if isinstance(state, dict) and "state_dict" in state and isinstance(state["state_dict"], dict):
        state = state["state_dict"]
    if not isinstance(state, dict) or not all(isinstance(v, torch.Tensor) for v in state.values()):
        raise CheckpointError(f"{path}: expected a flat state dict of tensors (an official SEMM checkpoint)")
    expanded = [k for k, v in state.items() if v.untyped_storage().nbytes() < v.numel() * v.element_size()]
    if expanded:  # a 4-byte storage viewed as 40000 x 541: copying it would allocate what it only pretends to hold
        raise CheckpointError(f"{path}: tensors such as {expanded[0]} are views larger than their storage; "
                              "this is no saved model (corrupt or hostile), ask for a plain state dict")
    missing = [p for p in INFERENCE_PREFIXES if not any(k.startswith(p) for k in state)]
    if missing:
        raise CheckpointError(
            f"{path}: not a SEMM checkpoint: no parameters under {', '.join(missing)} "
            f"(found e.g. {sorted(state)[:3]})"
        )
    config = config_from_state_dict(state, path)
    return config, state, {"format": "official-semm", "source": str(path)}


def config_from_state_dict(state: dict[str, torch.Tensor], source: str | Path = "checkpoint") -> ModelConfig:
    """Infer the architecture of an official-format state dict from its parameter shapes."""

    def shape(key: str) -> tuple[int, ...]:
        if key not in state:
            raise CheckpointError(f"{source}: parameter {key} is missing; the file fits no known SEMM architecture")
        return tuple(state[key].shape)

    def count(prefix: str) -> int:
        names = {k[len(prefix):].split(".")[0] for k in state if k.startswith(prefix)}
        return len(names)

    try:
        enc = [shape("E.FromRGB.Conv.weight")[0]]
        for i in range(count("E.DownToSpatialCode.")):
            enc.append(shape(f"E.DownToSpatialCode.ResBlockDownBy{2 ** i}.conv2.Conv.weight")[0])
        n_sp = len(enc) - 1
        glob = [shape(f"E.DownToGlobalCode.ConvLayerDownBy{2 ** (n_sp + i)}.Conv.weight")[0]
                for i in range(count("E.DownToGlobalCode."))]
        structure_channels = shape("E.ToSpatialCode.1.Conv.weight")[0]
        texture_dim = shape("E.ToGlobalCode.0.weight")[0]
        head = [shape(f"G.HeadResnetBlock{i}.conv2.conv.weight")[1]
                for i in range(sum(1 for k in {k.split(".")[1] for k in state if k.startswith("G.")}
                                   if k.startswith("HeadResnetBlock")))]
        up = [shape(f"G.UpsamplingResBlock{2 ** (4 + j)}.conv2.conv.weight")[1] for j in range(n_sp)]
        image_channels = shape("E.FromRGB.Conv.weight")[1]
        size = 8 * 2 ** n_sp
        structure_numel = structure_channels * (size >> n_sp) ** 2
        mapping_layers = count("TExp.mapping.layers.")
        mapping_dim, texp_in = shape("TExp.mapping.layers.0.weight")
        disc = {}
        if "D.stylegan2_D.convs.0.Conv.weight" in state:
            dch = [shape("D.stylegan2_D.convs.0.Conv.weight")[0]]
            dch += [shape(f"D.stylegan2_D.convs.{i}.conv2.Conv.weight")[0]
                    for i in range(1, count("D.stylegan2_D.convs."))]
            disc = {"discriminator_channels": tuple(dch),
                    "num_logits": shape("D.stylegan2_D.final_linear.1.weight")[0]}
        config = ModelConfig(
            name="official", encoder_channels=tuple(enc), encoder_global_channels=tuple(glob),
            structure_channels=structure_channels, texture_dim=texture_dim,
            generator_head_channels=tuple(head), generator_up_channels=tuple(up),
            num_expression=texp_in - structure_numel, mapping_dim=mapping_dim, mapping_layers=mapping_layers,
            image_channels=image_channels, size=size, **disc)
    except (ValueError, IndexError, InputError) as exc:
        raise CheckpointError(f"{source}: parameter shapes fit no known SEMM architecture ({exc})") from None
    paper = CONFIGS["paper"]
    return paper if replace(config, name=paper.name) == paper else config


def select_weights(state: dict[str, torch.Tensor], with_discriminator: bool) -> dict[str, torch.Tensor]:
    """The entries a model needs: E, G, T_exp, T_age (and D); drops buffers like lpips_loss.* or roi_mask,
    and the fixed blur kernels the official file stores (they are constants of the architecture)."""
    prefixes = INFERENCE_PREFIXES + (("D.",) if with_discriminator else ())
    return {k: v for k, v in state.items()
            if k.startswith(prefixes) and not k.endswith(("Blur.kernel", "blur.kernel", "upsample.kernel"))}
