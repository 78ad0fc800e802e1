"""LPIPS v0.1 (AlexNet) in plain torch, for the paper's perceptual metric on displacement maps.

Why here: the official `lpips` package needs torchvision (which does not install beside this project's
pinned torch build) and downloads AlexNet from the internet at run time. This module reproduces it from a
plain weights file (`lpips_alex_v0.1.npz`: `conv{i}_kernel_hwio`, `conv{i}_bias`, `lin{i}` for i = 0..4):

    input in [-1, 1] -> (x - shift) / scale -> AlexNet relu1..relu5 (torchvision geometry) ->
    per layer: unit-normalise over channels, squared difference, 1x1 non-negative `lin` weights,
    spatial mean -> sum over the five layers.

Displacement maps (SEMM's metric): the displacement channel in model units, clamped to [-1, 1], repeated to
three grey channels and fed as is. Model units, d = (png16 - 32768) / 32768, already live in [-1, 1]
(neutral 0), which is the range LPIPS expects; no per-map rescaling, so a flat map and a wrinkled one
compare on the same absolute scale. See `displacement_to_rgb`.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from ..errors import InputError

SHIFT = (-0.030, -0.088, -0.188)
SCALE = (0.458, 0.448, 0.450)
# (stride, padding, max-pool before the conv) of torchvision's AlexNet.features convs.
_GEOMETRY = ((4, 2, False), (1, 2, True), (1, 1, True), (1, 1, False), (1, 1, False))
_CHANNELS = (64, 192, 384, 256, 256)
_KERNELS = (11, 5, 3, 3, 3)


class LPIPS(torch.nn.Module):
    """LPIPS v0.1 with AlexNet features; `LPIPS.from_npz(path)` builds it from the weights file."""

    def __init__(self, convs: list[tuple[np.ndarray, np.ndarray]], lins: list[np.ndarray]):
        super().__init__()
        for i, ((w, b), lin) in enumerate(zip(convs, lins)):
            self.register_buffer(f"w{i}", torch.from_numpy(np.ascontiguousarray(w, np.float32)))
            self.register_buffer(f"b{i}", torch.from_numpy(np.ascontiguousarray(b, np.float32)))
            self.register_buffer(f"lin{i}", torch.from_numpy(np.ascontiguousarray(lin, np.float32)).view(1, -1, 1, 1))
        self.register_buffer("shift", torch.tensor(SHIFT).view(1, 3, 1, 1))
        self.register_buffer("scale", torch.tensor(SCALE).view(1, 3, 1, 1))
        self.eval().requires_grad_(False)

    @classmethod
    def from_npz(cls, path: str | os.PathLike) -> "LPIPS":
        """Load `lpips_alex_v0.1.npz`; raises InputError saying what is missing or malformed."""
        path = Path(path)
        if not path.is_file():
            raise InputError(f"LPIPS weights file not found: {path}; pass the AlexNet v0.1 weights "
                             "(lpips_alex_v0.1.npz, arrays conv{i}_kernel_hwio, conv{i}_bias, lin{i})")
        try:
            with np.load(path, allow_pickle=False) as z:
                arrays = {k: z[k] for k in z.files}
        except Exception as exc:
            raise InputError(f"{path}: not a readable .npz weights file ({exc})") from None
        convs, lins, c_in = [], [], 3
        for i, (c_out, k) in enumerate(zip(_CHANNELS, _KERNELS)):
            names = (f"conv{i}_kernel_hwio", f"conv{i}_bias", f"lin{i}")
            missing = [n for n in names if n not in arrays]
            if missing:
                raise InputError(f"{path}: not LPIPS AlexNet v0.1 weights: {', '.join(missing)} missing")
            kernel, bias, lin = (arrays[n] for n in names)
            expected = ((k, k, c_in, c_out), (c_out,), (c_out,))
            for n, a, shape in zip(names, (kernel, bias, lin.reshape(-1)), expected):
                if a.shape != shape or not np.isfinite(a).all():
                    raise InputError(f"{path}: {n} should be {shape} finite floats, got {a.shape}")
            if (lin < 0).any():
                raise InputError(f"{path}: lin{i} has negative weights; LPIPS v0.1 weights are non-negative")
            convs.append((kernel.transpose(3, 2, 0, 1), bias))  # HWIO -> torch OIHW (both cross-correlate)
            lins.append(lin.reshape(-1))
            c_in = c_out
        return cls(convs, lins)

    def features(self, x: torch.Tensor) -> list[torch.Tensor]:
        """AlexNet relu1..relu5 of scaled inputs (N, 3, H, W)."""
        x = (x - self.shift) / self.scale
        out = []
        for i, (stride, pad, pool) in enumerate(_GEOMETRY):
            if pool:
                x = F.max_pool2d(x, 3, 2)
            x = F.relu(F.conv2d(x, getattr(self, f"w{i}"), getattr(self, f"b{i}"), stride=stride, padding=pad))
            out.append(x)
        return out

    def forward(self, x0: torch.Tensor, x1: torch.Tensor) -> torch.Tensor:
        """LPIPS distances (N,) between image batches (N, 3, H, W) in [-1, 1] (H, W at least 32 or so)."""
        if x0.shape != x1.shape or x0.ndim != 4 or x0.shape[1] != 3:
            raise InputError(f"LPIPS needs two (N, 3, H, W) batches of one shape, got {tuple(x0.shape)} "
                             f"and {tuple(x1.shape)}")
        n = x0.shape[0]
        feats = [_unit(f) for f in self.features(torch.cat([x0, x1]))]
        return self.compare([f[:n] for f in feats], [f[n:] for f in feats])

    def compare(self, f0: list[torch.Tensor], f1: list[torch.Tensor]) -> torch.Tensor:
        """LPIPS (N,) from two lists of unit-normalised features (`embed`), aligned pairwise."""
        total = f0[0].new_zeros(f0[0].shape[0])
        for i, (a, b) in enumerate(zip(f0, f1)):
            total = total + ((a - b) ** 2 * getattr(self, f"lin{i}")).sum(1).mean((1, 2))
        return total

    @torch.inference_mode()
    def embed(self, maps, batch_size: int = 16) -> list[torch.Tensor]:
        """Unit-normalised AlexNet features of displacement maps (N, H, W) in model units, for `compare`.

        Lets one map be compared with many (all-to-all evaluation) at the cost of one forward pass each;
        about 2.5 MB of features per 256 x 256 map.
        """
        maps = np.asarray(maps, np.float32)
        if maps.ndim != 3:
            raise InputError(f"LPIPS.embed needs a stack (N, H, W) of maps, got shape {maps.shape}")
        parts = [[_unit(f) for f in self.features(displacement_to_rgb(maps[i:i + batch_size]))]
                 for i in range(0, len(maps), batch_size)]
        return [torch.cat(layer) for layer in zip(*parts)]

    @torch.inference_mode()
    def distance(self, a, b, batch_size: int = 16) -> np.ndarray | float:
        """LPIPS between displacement maps in model units: (H, W) pairs -> float; (N, H, W) -> (N,) array.

        Each map is clamped to [-1, 1] and repeated to three grey channels (`displacement_to_rgb`).
        """
        a, b = np.asarray(a, np.float32), np.asarray(b, np.float32)
        if a.shape != b.shape or a.ndim not in (2, 3):
            raise InputError(f"LPIPS.distance needs two maps (H, W) or stacks (N, H, W) of one shape, got "
                             f"{a.shape} and {b.shape}")
        single = a.ndim == 2
        a, b = (a[None], b[None]) if single else (a, b)
        out = np.concatenate([self(displacement_to_rgb(a[i:i + batch_size]), displacement_to_rgb(b[i:i + batch_size]))
                              .numpy() for i in range(0, len(a), batch_size)])
        return float(out[0]) if single else out


def _unit(x: torch.Tensor, eps: float = 1e-10) -> torch.Tensor:
    """Normalise each feature vector over channels (the official `normalize_tensor`)."""
    return x / (torch.sqrt((x * x).sum(1, keepdim=True)) + eps)


def displacement_to_rgb(maps) -> torch.Tensor:
    """Displacement maps (N, H, W) in model units -> (N, 3, H, W) LPIPS input: clamp to [-1, 1], grey."""
    t = torch.as_tensor(np.asarray(maps, np.float32))
    if not torch.isfinite(t).all():
        raise InputError("LPIPS input has NaN or infinite values")
    return t.clamp(-1, 1)[:, None].expand(-1, 3, -1, -1)
