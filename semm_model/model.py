"""`DetailModel`: the one small API everything else uses (load, encode, edit, decode, frame, set_noise).

A face's details are a `DetailCode`: the structure + texture code, and, for a code made by `encode`, the
map it was made from, its line map and age. Encoding runs once per identity; each animation frame is
`frame(code, expression, age)`: that map plus the predicted change (the model file's `ChangeModel` where it
has one, else the networks' `decode(edit(...)) - decode(code)`), so a face keeps every pore of its own map
at rest. The generator's noise is fixed per model (seeded), so equal inputs give equal maps every time.

The networks run on torch, or on ONNX Runtime from graphs exported by `scripts/build/export_onnx.py`
(`load(..., backend="onnx")`, the default where torch is not installed; see `onnx_graphs`). torch is
imported only for the torch backend, so the ONNX path, `frame` and `change` run on numpy alone.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import os
import struct
import warnings
import zlib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING, Mapping, Sequence

import numpy as np

from . import key_names
from . import vocabulary
from .vocabulary import REFERENCE_AGE
from .change_model import (PREFIX as CHANGE_PREFIX, ChangeModel, age_reach, compose, line_depth,
                           line_weight)
from .net.config import ModelConfig, get_config
from .maps.detail_maps import MAP_SIZE, check_line_map, check_map, downsample
from .maps.distance_field import LINE_VALUE, distance_field as make_distance_field, lines_from_distance_field
from .errors import BackendError, CheckpointError, DetailMapError, InputError
from .identity import IdentityMaps
from .input_checks import checked
from .maps.line_edit import edited_map
from .maps.line_maps import apply_sketch
from .net.onnx_graphs import OnnxNetworks, folder_for
from .maps.regions import edge_fade
from .maps.wrinkle_lines import extract_lines
from .region_strengths import RegionStrengths

if TYPE_CHECKING:
    from .net.networks import SEMM

DEFAULT_WEIGHTS = "default.safetensors"
NOISE_PREFIX = "noise."
NOISE_LIMIT = 16.0  # noise maps are unit Gaussian samples (the default's reach 4.6): past 16 sigma is no sample
WEIGHT_LIMIT = 1e5  # the largest weight a trained model holds is ~500 (equalised learning rate); 1e30 is damage

Expression = Mapping[str, float] | Sequence[float] | np.ndarray
BACKENDS = ("torch", "onnx")


def _torch():
    """torch, or a BackendError saying to use the onnx backend."""
    try:
        import torch
    except ImportError:
        raise BackendError("torch is not installed: load the model with backend='onnx' (ONNX Runtime), or "
                           "install torch==2.13.0") from None
    return torch


def default_backend() -> str:
    """'torch' where torch imports, else 'onnx'."""
    try:
        _torch()
    except BackendError:
        return "onnx"
    return "torch"


@dataclass(frozen=True, eq=False)
class DetailCode:
    """The latent code of one face's details: structure (C, S, S) and texture (T,), float32; for a code
    made by `encode`, also the map it remembers (256, 256 float32), its line map (bool) and its age; and,
    for a face whose own detail is finer, that map at its size (`detail`, N x N up to 4096), which frames
    are composed at. The networks see the 256 map; `to_bytes` keeps it, not `detail` (save that as an image
    and give it back with `with_detail`)."""

    structure: np.ndarray
    texture: np.ndarray
    displacement: np.ndarray | None = None
    lines: np.ndarray | None = None
    age: float = REFERENCE_AGE
    detail: np.ndarray | None = None

    _MAGIC = b"SEMMCODE"
    _HEADER = struct.Struct("<8sBHHHH")  # magic, version, C, H, W, texture length
    _MAP = struct.Struct("<fI")  # version 2: age, length of the zlib block (map float32 + packed lines)
    _CHECK = struct.Struct("<I")  # version 3: version 2, then a CRC-32 of everything before it

    def __post_init__(self) -> None:
        object.__setattr__(self, "age", vocabulary.check_age(self.age, "the code's age"))
        if self.detail is not None:
            if self.displacement is None:
                raise InputError("a code's fine detail needs the 256 map it refines: encode the map")
            object.__setattr__(self, "detail", check_map(self.detail, "the code's fine detail", size=None))

    @property
    def size(self) -> int:
        """The side of the frames this code makes: its `detail`'s, else 256."""
        return MAP_SIZE if self.detail is None else self.detail.shape[0]

    def with_detail(self, detail: np.ndarray | None, line_weight: np.ndarray | None = None) -> "DetailCode":
        """The same code with `detail` (N x N, e.g. read back from the image it was saved to) as its fine map,
        and its lines' weight at N when the caller has it (else drawn on first use)."""
        out = dataclasses.replace(self, detail=detail)
        if line_weight is not None:
            out.__dict__["detail_line_weight"] = check_map(line_weight, "the line weight", size=out.size)
        return out

    @functools.cached_property
    def line_weight(self) -> np.ndarray:
        """`change_model.line_weight` of the code's lines (computed once)."""
        return line_weight(self.lines)

    @functools.cached_property
    def detail_line_weight(self) -> np.ndarray:
        """The line weight at the code's size: its lines' valleys drawn at N (`regions.wrinkle_valley`)."""
        if self.size == MAP_SIZE:
            return self.line_weight
        return line_weight(self.lines, self.size)

    @functools.cached_property
    def age_reach(self) -> np.ndarray:
        """`change_model.age_reach` of the code's lines: where age deepens its own map (computed once)."""
        return age_reach(self.lines)

    @functools.cached_property
    def line_depth(self) -> np.ndarray:
        """`change_model.line_depth` of the code's map along its lines: how deep age makes them (computed once)."""
        return line_depth(self.displacement, self.lines)

    @functools.cached_property
    def fade(self) -> np.ndarray:
        """`regions.edge_fade` of the map's support: where the change fades out (computed once)."""
        return edge_fade(self.displacement != 0)

    def to_bytes(self) -> bytes:
        """Compact binary form: the code as float16 (4.2 kB for `realtime`), then, for a code that remembers
        its map, the map (float32, exact) and line map, zlib-compressed, and a checksum; e.g. to store in a .blend."""
        c, h, w = self.structure.shape
        version = 1 if self.displacement is None else 3
        header = self._HEADER.pack(self._MAGIC, version, c, h, w, self.texture.shape[0])
        out = header + self.structure.astype("<f2").tobytes() + self.texture.astype("<f2").tobytes()
        if version == 3:
            lines = np.zeros(self.displacement.shape, bool) if self.lines is None else self.lines
            block = zlib.compress(self.displacement.astype("<f4").tobytes() + np.packbits(lines).tobytes(), 6)
            out += self._MAP.pack(float(self.age), len(block)) + block
            out += self._CHECK.pack(zlib.crc32(out))
        return out

    @classmethod
    def from_bytes(cls, data: bytes) -> "DetailCode":
        n = cls._HEADER.size
        data = bytes(data)
        try:
            magic, version, c, h, w, t = cls._HEADER.unpack(data[:n])
        except struct.error:
            raise InputError("not a DetailCode: the data is too short") from None
        if magic != cls._MAGIC or version not in (1, 2, 3):
            raise InputError("not a DetailCode (wrong magic bytes or version)")
        if version == 3:  # a flipped byte in the code's values would otherwise pass as another face
            data, check = data[:-cls._CHECK.size], data[-cls._CHECK.size:]
            if len(check) < cls._CHECK.size or cls._CHECK.unpack(check)[0] != zlib.crc32(data):
                raise InputError("DetailCode data is truncated or corrupt: its checksum does not match")
        end = n + 2 * (c * h * w + t)
        values = np.frombuffer(data[n:end], dtype="<f2").astype(np.float32)
        if values.size != c * h * w + t:
            raise InputError(f"DetailCode data is truncated: {values.size} of {c * h * w + t} values")
        if version == 1 and len(data) != end:  # e.g. a version 3 code whose version byte flipped to 1
            raise InputError("DetailCode data is corrupt: it is longer than its version says")
        if not np.isfinite(values).all():
            raise InputError("DetailCode data is corrupt: it holds NaN or infinite values")
        structure, texture = values[: c * h * w].reshape(c, h, w), values[c * h * w:]
        if version == 1:
            return cls(structure, texture)
        size = 256 * 256
        expected = 4 * size + size // 8
        try:
            age, length = cls._MAP.unpack(data[end:end + cls._MAP.size])
            if len(data) != end + cls._MAP.size + length:  # version 2 has nothing after its map
                raise InputError("DetailCode data is corrupt: its length does not match its map's")
            inflate = zlib.decompressobj()  # bounded: a map that inflates past its size is refused unread
            block = inflate.decompress(data[end + cls._MAP.size:], expected + 1)
        except (struct.error, zlib.error):
            raise InputError("DetailCode data is truncated or corrupt: its map cannot be read") from None
        if len(block) != expected or not inflate.eof:
            raise InputError("DetailCode data is corrupt: its map has the wrong size")
        displacement = np.frombuffer(block[:4 * size], "<f4").reshape(256, 256).astype(np.float32)
        if not np.isfinite(displacement).all():
            raise InputError("DetailCode data is corrupt: its map holds NaN or infinite values")
        lines = np.unpackbits(np.frombuffer(block[4 * size:], np.uint8)).reshape(256, 256).astype(bool)
        return cls(structure, texture, displacement, lines, float(age))

    def save(self, path: str | os.PathLike) -> None:
        Path(path).write_bytes(self.to_bytes())

    @classmethod
    def load(cls, path: str | os.PathLike) -> "DetailCode":
        path = Path(path)
        if not path.is_file():
            raise InputError(f"detail code file not found: {path}")
        return cls.from_bytes(path.read_bytes())


@dataclass(frozen=True, eq=False)
class LineEdit:
    """A face's wrinkle lines changed, `before` to `after` (256 x 256 bool), and the code that carries them
    (`DetailModel.edit_lines`); `code` is None when the lines did not change."""

    code: DetailCode | None
    before: np.ndarray
    after: np.ndarray

    @property
    def changed(self) -> bool:
        return self.code is not None


class DetailModel:
    """A SEMM detail model ready for inference; `DetailModel.load()` gives the bundled default."""

    def __init__(self, net: "SEMM | OnnxNetworks", info: dict | None = None, noise_seed: int = 0,
                 change_model: ChangeModel | None = None):
        if isinstance(net, OnnxNetworks):
            self._nets, self.net = net, None
        else:
            from .net.networks import Inference
            self._nets = Inference(net)
            self.net = self._nets.net  # the torch SEMM (None on the onnx backend)
        self.config: ModelConfig = self._nets.cfg
        self.info = dict(info or {})
        self.change_model = change_model
        self._warned_range = False
        self.set_noise(net.noise if self.backend == "onnx" else self.default_noise(noise_seed))

    @property
    def backend(self) -> str:
        """'torch' or 'onnx': what runs the networks."""
        return self._nets.backend

    # ------------------------------------------------------------------ construction and files
    @classmethod
    def load(cls, path: str | os.PathLike | None = None, backend: str | None = None,
             threads: int | None = None) -> "DetailModel":
        """Load a model file: None -> the bundled default; `.safetensors` (+ JSON) -> our own format;
        anything else is read as an official SEMM `.pth` state dict (recognised by its keys).

        `backend` "torch" (the default where torch imports) or "onnx": ONNX Runtime on the graphs that
        `scripts/build/export_onnx.py` wrote to `<stem>.onnx/` beside the file, or to the folder `path` names.
        `threads` caps ONNX Runtime's threads per call (torch's are `torch.set_num_threads`)."""
        requested, backend = backend, default_backend() if backend is None else backend
        if backend not in BACKENDS:
            raise InputError(f"unknown backend {backend!r}; choose one of {list(BACKENDS)}")
        if path is None:
            path = Path(str(resources.files("semm_model") / "weights" / DEFAULT_WEIGHTS))
            if requested != "torch" and not path.is_file() and folder_for(path).is_dir():
                path, backend = folder_for(path), "onnx"  # an install with only the graphs (the extension)
            elif not path.is_file():
                raise CheckpointError(
                    f"the bundled default model is missing ({path}); reinstall the package, or train one "
                    "with `python -m semm_model.training.train` and pass its path")
        path = Path(path)
        if backend == "onnx":
            source = None if path.is_dir() else path
            if source is not None and not source.is_file():
                raise CheckpointError(f"model file not found: {source}")
            nets = OnnxNetworks(folder_for(path), source=source, threads=threads)
            try:
                return cls(nets, info={**nets.info, "path": str(path)}, change_model=ChangeModel.from_tensors(nets.change))
            except InputError as exc:
                raise CheckpointError(f"{folder_for(path)}: {exc}") from None
        if path.is_dir():
            raise CheckpointError(f"{path} is a folder, not a model file: load ONNX graphs with backend='onnx'")
        torch = _torch()
        from .net.checkpoints import load_checkpoint, select_weights
        from .net.networks import SEMM
        config, state, meta = load_checkpoint(path)
        net = SEMM(config)
        weights = select_weights(state, with_discriminator=False)
        expected = net.state_dict()
        missing = sorted(set(expected) - set(weights))
        if missing:
            raise CheckpointError(f"{path}: {len(missing)} parameters are missing, e.g. {missing[:3]}")
        for key, value in weights.items():
            if key not in expected:
                raise CheckpointError(f"{path}: unexpected parameter {key} for a {config.name} model")
            if value.shape != expected[key].shape:
                raise CheckpointError(f"{path}: {key} has shape {tuple(value.shape)}, the architecture "
                                      f"inferred from the file needs {tuple(expected[key].shape)}")
            if value.is_floating_point() and not (torch.isfinite(value).all() and value.abs().max() <= WEIGHT_LIMIT):
                raise CheckpointError(f"{path}: {key} holds NaN, infinite or absurd values (beyond "
                                      f"+-{WEIGHT_LIMIT:g}: a corrupt file?); download or train it again")
        net.load_state_dict(weights)
        try:
            change = ChangeModel.from_tensors({k: v.float().numpy() for k, v in state.items()
                                               if k.startswith(CHANGE_PREFIX)})
        except InputError as exc:
            raise CheckpointError(f"{path}: {exc}") from None
        model = cls(net, info={**meta, "path": str(path)}, noise_seed=int(meta.get("noise_seed", 0)),
                    change_model=change)
        noise = [state[k] for k in sorted(k for k in state if k.startswith(NOISE_PREFIX))]
        if noise:
            model.set_noise(noise)
        return model

    @classmethod
    def random(cls, config: str | ModelConfig = "small", seed: int = 0) -> "DetailModel":
        """An untrained model with seeded random weights (for tests, and for rigging before training)."""
        _torch().manual_seed(seed)
        from .net.networks import SEMM
        cfg = get_config(config) if isinstance(config, str) else config
        return cls(SEMM(cfg), info={"training": "none (random initialisation)", "seed": seed}, noise_seed=seed)

    def save(self, path: str | os.PathLike, info: dict | None = None) -> Path:
        """Save as safetensors (weights and the fixed noise) plus a JSON config beside it (torch backend)."""
        if self.net is None:
            raise BackendError("saving a model file needs the torch networks; load the model with backend='torch'")
        torch = _torch()
        from .net.checkpoints import save_checkpoint
        state = {k: v for k, v in self.net.state_dict().items() if not k.startswith("D.")}
        state.update({f"{NOISE_PREFIX}{i:02d}": torch.from_numpy(n) for i, n in enumerate(self.noise_maps)})
        if self.change_model is not None:
            state.update({k: torch.from_numpy(v) for k, v in self.change_model.to_tensors().items()})
        keep = {k: v for k, v in self.info.items()
                if k not in ("path", "config", "format", "format_version", "weights_sha256")}
        return save_checkpoint(path, state, self.config, {**keep, **(info or {})})

    def with_change_model(self, change_model: ChangeModel | None) -> "DetailModel":
        """The same networks with `change_model` predicting every frame's change (None: the networks do)."""
        other = copy.copy(self)
        other.change_model = change_model
        return other

    # ------------------------------------------------------------------ noise
    def noise_shapes(self) -> list[tuple[int, ...]]:
        """Shapes of the generator's noise maps in module order: (1, 1, r, r), two per block."""
        sizes = [self.config.structure_size] * len(self.config.generator_head_channels)
        sizes += [self.config.structure_size * 2 ** (j + 1) for j in range(len(self.config.generator_up_channels))]
        return [(1, 1, r, r) for r in sizes for _ in range(2)]

    def default_noise(self, seed: int) -> list[np.ndarray]:
        """The seeded noise maps a model without stored noise uses (torch's generator, so it needs torch)."""
        torch = _torch()
        g = torch.Generator().manual_seed(seed)
        return [torch.randn(s, generator=g).numpy() for s in self.noise_shapes()]

    def set_noise(self, maps: Sequence) -> None:
        """Fix the generator's noise maps (module order, as the official list `noise_00`..); `noise_maps`
        holds them, float32."""
        shapes = self.noise_shapes()
        if len(maps) != len(shapes):
            raise InputError(f"expected {len(shapes)} noise maps, got {len(maps)}")
        fixed = []
        for i, (m, shape) in enumerate(zip(maps, shapes)):
            a = np.array(m, dtype=np.float32).reshape(-1)
            if a.size != int(np.prod(shape)) or not np.isfinite(a).all():
                raise InputError(f"noise map {i} must be {shape} finite floats, got {tuple(np.shape(m))}")
            if np.abs(a).max(initial=0) > NOISE_LIMIT:
                raise InputError(f"noise map {i} reaches {np.abs(a).max():g}; a noise map is unit Gaussian "
                                 f"noise, within +-{NOISE_LIMIT:g}")
            fixed.append(a.reshape(shape))
        self.noise_maps = fixed
        self._nets.set_noise(fixed)

    # ------------------------------------------------------------------ inference
    def encode(self, displacement, lines=None, distance_field=None, age: float | None = None) -> DetailCode:
        """Encode a displacement map (model units) with its wrinkle lines: a binary line map, or a ready
        distance-field channel; with neither, lines are extracted from the displacement. The code remembers
        the map, its lines and `age` (the age the map shows, default REFERENCE_AGE) for `frame`. A map finer
        than 256 (any `detail_maps.MAP_SIZES`) is encoded from its 256 version and kept as the code's `detail`."""
        fine = check_map(displacement, "displacement", size=None)
        d = downsample(fine) if fine.shape[0] != MAP_SIZE else fine
        if distance_field is not None:
            if lines is not None:
                raise InputError("give either `lines` or `distance_field`, not both")
            df = check_map(distance_field, "distance field")
            if df.min() < LINE_VALUE - 1e-4 or df.max() > 1e-4:
                raise DetailMapError(f"distance field must lie in [-0.1, 0], got [{df.min():.3g}, {df.max():.3g}]; "
                                     "pass a binary map as `lines` instead")
        else:
            if lines is None:
                lines = extract_lines(d)
            lines = check_line_map(lines)
            df = make_distance_field(lines)
        if lines is None:  # a ready distance field: its line pixels
            lines = lines_from_distance_field(df)
        structure, texture = self._nets.encode(np.stack([df, d])[None].astype(np.float32))
        return DetailCode(structure[0], texture[0], d.copy(), np.asarray(lines, bool),
                          REFERENCE_AGE if age is None else float(age), None if fine is d else fine.copy())

    def encode_line_edit(self, displacement, lines_before, lines_after, age: float | None = None) -> DetailCode:
        """Encode a line-map edit: `displacement` with its own lines `lines_before`, to carry `lines_after`
        instead; the code remembers the map smoothed where lines changed, with valleys along the drawn lines
        (drawn lines become valleys, erased ones flatten; see `semm_model.maps.line_edit`). A finer map is edited at
        its size too (its valleys drawn there), its 256 version as before."""
        fine = check_map(displacement, "displacement", size=None)
        before, after = check_line_map(lines_before, "lines before"), check_line_map(lines_after, "lines after")
        if fine.shape[0] == MAP_SIZE:
            return self.encode(edited_map(fine, before, after, age=age), lines=after, age=age)
        code = self.encode(edited_map(downsample(fine), before, after, age=age), lines=after, age=age)
        return code.with_detail(edited_map(fine, before, after, age=age))

    def encode_identity(self, identity, lines=None) -> DetailCode:
        """An `identity.IdentityMaps` as a code (with its finer `detail` where it has one): with its own lines,
        or carrying edited `lines` instead (a sketch: `encode_line_edit`)."""
        code = (self.encode(identity.displacement, lines=identity.lines, age=identity.age) if lines is None
                else self.encode_line_edit(identity.displacement, identity.lines, lines, age=identity.age))
        return code if identity.detail is None else code.with_detail(identity.detail_with(lines))

    def edit_lines(self, identity, before=None, after=None, draw=(), erase=()) -> LineEdit:
        """The identity (`identity.IdentityMaps`) encoded again with its current line map `before` (None: its
        own lines) changed: replaced by `after` (an imported map), or with sketched strokes
        (`line_maps.SurfaceStroke`s) drawn in from `draw` and rubbed out by `erase`. One call for a sketch:
        nothing is encoded when nothing changed."""
        if not isinstance(identity, IdentityMaps):
            raise InputError(f"edit_lines needs the face's identity.IdentityMaps (`identity_store.identity_source`, "
                             f"`identity.from_maps`), not {type(identity).__name__}")
        before = identity.lines if before is None else check_line_map(before, "the current line map")
        after = apply_sketch(before, draw, erase) if after is None else check_line_map(after, "the line map")
        if np.array_equal(before, after):
            return LineEdit(None, before, after)
        return LineEdit(self.encode_identity(identity, after), before, after)

    def edit(self, code: DetailCode, expression: Expression | None = None, age: float | None = None) -> DetailCode:
        """Move a code to an expression (the 51-vector in FaceScape order, or a dict of channel names)
        and/or an age in years: expression alone applies T_exp, age alone T_age, both T_exp then T_age."""
        structure, texture = self._code_arrays(code)  # the result is latent only: no remembered map
        if expression is not None:
            structure = self._nets.expression(structure, self.expression_condition(expression)[None])
        if age is not None:
            value = np.array([vocabulary.age_to_network(age)], np.float32)
            structure, texture = self._nets.age(structure, texture, value)
        return DetailCode(structure[0], texture[0])

    def frame(self, code: DetailCode, expression: Expression | None = None, age: float | None = None,
              features: float = 1.0, regions: RegionStrengths | None = None) -> np.ndarray:
        """The map the rig shows (`code.size` square) float32: the code's own map (its `decode` when it
        remembers none), plus, for an expression and/or an age in years, the predicted change from it;
        `features` (0..1) scales the change's base-mesh residue layer (lid, lip and nostril outlines: 1 for
        FaceScape's topology, 0 for a mesh that models its own features). A code with finer `detail` gets
        that map plus the change `fields` upsampled (`change_model.compose`): its own pores stay, and the
        lines the change deepens are valleys drawn at its size. `regions` weights the change by region
        (`region_strengths.RegionStrengths`); never the map at rest."""
        base = code.displacement if code.displacement is not None else self.decode(code)
        if expression is None and age is None:
            return np.array(base if code.detail is None else code.detail, np.float32)
        if code.detail is None:
            return (base + self.change(code, expression, age, features, regions)).astype(np.float32)
        return compose(self.fields(code, expression, age, features, regions), code.detail, code.detail_line_weight)

    def change(self, code: DetailCode, expression: Expression | None = None, age: float | None = None,
               features: float = 1.0, regions: RegionStrengths | None = None) -> np.ndarray:
        """The predicted change (256, 256) of the code's map for an expression and/or an age in years, with
        the base-mesh residue layer at `features`: the model file's `ChangeModel` where it has one, else
        `decode(edit(code, ...)) - decode(code)` (whose residue is not apart: `features` does not apply; nor
        do `regions`' curves, which need the change model's drive: their strengths do)."""
        regions = _checked_regions(regions)
        if self.change_model is None or code.displacement is None:
            out = self.decode(self.edit(code, expression, age)) - self.decode(code)
            return out if regions is None else (out * regions.gains(np.zeros(vocabulary.N_CHANNELS))[1]).astype(np.float32)
        e, years, features = self._change_inputs(code, expression, age, features)
        return self.change_model.predict(e, years, code.displacement, code.line_weight, code.fade, features,
                                         code.age_reach, code.line_depth, regions)

    def fields(self, code: DetailCode, expression: Expression | None = None, age: float | None = None,
               features: float = 1.0, regions: RegionStrengths | None = None) -> np.ndarray:
        """The change as three smooth (256, 256) fields (`ChangeModel.fields`): added anywhere, per unit of
        line weight, per unit of the face's own map. A map of any size composes its frame from them
        (`change_model.compose`); the rig's material does the same on the GPU, so a frame writes only these.
        Without a change model, the networks' `change` is the first field. `regions` weights them by region."""
        regions = _checked_regions(regions)
        if self.change_model is None or code.displacement is None:
            out = np.zeros((3, MAP_SIZE, MAP_SIZE), np.float32)
            out[0] = self.change(code, expression, age, features, regions)
            return out
        e, years, features = self._change_inputs(code, expression, age, features)
        return self.change_model.fields(e, years, code.fade, features, code.age_reach, code.line_depth, regions)

    def _change_inputs(self, code: DetailCode, expression, age, features) -> tuple[np.ndarray, float, float]:
        """The change model's inputs: the expression clamped to 0..1 (warned once), the years from the code's
        age, the checked residue strength."""
        e = (np.zeros(vocabulary.N_CHANNELS, np.float32) if expression is None
             else key_names.expression_vector(expression))
        if e.min() < 0 or e.max() > 1:  # the change model is linear: -10 or 1e6 would extrapolate wildly
            if not self._warned_range:
                warnings.warn(f"expression values outside 0..1 (here {e.min():.3g} to {e.max():.3g}) are clamped "
                              "to 0..1; check the shape keys and channel gains", stacklevel=3)
                self._warned_range = True
            e = np.clip(e, 0.0, 1.0)
        years = 0.0 if age is None else vocabulary.check_age(age) - code.age
        return e, years, checked(features, "features", 0.0, 1.0)

    def decode(self, code: DetailCode) -> np.ndarray:
        """The displacement map (256, 256) float32 in model units."""
        return self.generate(code)[1]

    def generate(self, code: DetailCode) -> tuple[np.ndarray, np.ndarray]:
        """Both output channels: (distance field in [-0.1, 0], displacement)."""
        out = self._nets.generate(*self._code_arrays(code))
        return out[0].copy(), out[1].copy()

    def expression_condition(self, expression: Expression) -> np.ndarray:
        """The T_exp condition for a 51-channel expression: the 29 official columns, or all 51."""
        vec = key_names.expression_vector(expression)
        if self.config.num_expression == len(vocabulary.PAPER_COLUMNS):
            return key_names.paper_condition(vec).astype(np.float32)
        if self.config.num_expression == len(vec):
            return vec.astype(np.float32)
        raise InputError(f"this model reads {self.config.num_expression} expression columns, which fits no "
                         "known vocabulary (29 official or 51 FaceScape channels)")

    def _code_arrays(self, code: DetailCode) -> tuple[np.ndarray, np.ndarray]:
        if not isinstance(code, DetailCode):
            raise InputError(f"expected a DetailCode (from model.encode), got {type(code).__name__}")
        cfg = self.config
        s_shape = (cfg.structure_channels, cfg.structure_size, cfg.structure_size)
        if code.structure.shape != s_shape or code.texture.shape != (cfg.texture_dim,):
            raise InputError(f"this code has shapes {code.structure.shape} + {code.texture.shape}, but the model "
                             f"expects {s_shape} + ({cfg.texture_dim},): was it made by another model?")
        return (np.ascontiguousarray(code.structure, np.float32)[None],
                np.ascontiguousarray(code.texture, np.float32)[None])


def _checked_regions(regions) -> RegionStrengths | None:
    """`regions` when it is a RegionStrengths that changes anything, None for none or all 1 (the change as it
    was, bit for bit); an InputError for anything else."""
    if regions is None:
        return None
    if not isinstance(regions, RegionStrengths):
        raise InputError(f"regions must be a RegionStrengths, not {type(regions).__name__}")
    return None if regions.is_default else regions
