"""Architecture configuration: one small dataclass, and the named configs (`paper`, `small`, `realtime`)."""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields

from ..errors import InputError

MAX_WIDTH = 4096  # channels, code sizes, mapping width, map size: far past any SEMM, short of a memory bomb
MAX_STAGES = 16  # entries of a channel list, mapping layers
MAX_PARAMETERS = 400_000_000  # about 1.6 GB of float32: refused before a single tensor is allocated


@dataclass(frozen=True)
class ModelConfig:
    """Every number that shapes the networks. `paper` is the official SEMM architecture."""

    name: str = "paper"
    encoder_channels: tuple[int, ...] = (8, 16, 32, 64, 128, 256)  # FromRGB, then after each 2x downsampling
    encoder_global_channels: tuple[int, ...] = (512, 512)  # the two convolutions down to the texture code
    structure_channels: int = 8  # structure code: structure_channels x 8 x 8
    texture_dim: int = 64  # texture code length
    generator_head_channels: tuple[int, ...] = (64, 128)  # resolution-preserving blocks at 8 x 8
    generator_up_channels: tuple[int, ...] = (128, 128, 128, 64, 32)  # 16, 32, 64, 128, 256
    discriminator_channels: tuple[int, ...] = (32, 64, 128, 256, 256, 512, 512)  # 256 down to 4
    num_expression: int = 29  # condition width of T_exp: 29 (official columns) or 51 (all channels)
    mapping_dim: int = 512  # hidden width of T_exp / T_age
    mapping_layers: int = 4
    num_logits: int = 27  # discriminator heads: 20 key expressions + 7 age groups
    image_channels: int = 2  # [distance field, displacement]
    io_scale: float = 1.0  # maps are multiplied by this into E and divided by it out of G; the official
    # model works in raw model units (1.0), ours in about unit variance, which trains far faster
    size: int = 256

    def __post_init__(self) -> None:
        """Every size a positive int (bools are not ints here), channel lists non-empty, io_scale positive."""
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name == "name":
                ok = isinstance(value, str) and bool(value)
            elif f.name == "io_scale":
                ok = isinstance(value, (int, float)) and not isinstance(value, bool) and value > 0
            elif isinstance(f.default, tuple):
                ok = (isinstance(value, tuple) and len(value) > 0
                      and all(isinstance(v, int) and not isinstance(v, bool) and v > 0 for v in value))
            else:
                ok = isinstance(value, int) and not isinstance(value, bool) and value > 0
            if not ok:
                raise InputError(f"model config {f.name} = {value!r} is not valid: sizes are positive whole "
                                 "numbers (lists of them for the channel lists)")
            sizes = value if isinstance(value, tuple) else (value,) if isinstance(value, int) else ()
            if len(sizes) > MAX_STAGES or any(v > MAX_WIDTH for v in sizes) or (
                    f.name == "mapping_layers" and value > MAX_STAGES):
                raise InputError(f"model config {f.name} = {value!r} is too large (at most {MAX_WIDTH} wide and "
                                 f"{MAX_STAGES} deep): a file asking for this is corrupt or hostile")
        if self.size >> (len(self.encoder_channels) - 1) < 1:
            raise InputError(f"model config: a {self.size} px map cannot go through {len(self.encoder_channels)} "
                             "encoder stages")

        if self.parameters() > MAX_PARAMETERS:
            raise InputError(f"model config: about {self.parameters() / 1e6:.0f}M parameters, more than the "
                             f"{MAX_PARAMETERS / 1e6:.0f}M this library builds; a file asking for this is corrupt")

    def parameters(self) -> int:
        """An upper estimate of the weights the networks hold (3 x 3 convolutions, two per block; the mappings),
        to refuse absurd sizes before allocating them."""
        def convs(channels, c_in):
            total = 0
            for c in channels:
                total, c_in = total + 2 * 9 * c_in * c + c * c, c
            return total, c_in
        e, c = convs(self.encoder_channels, self.image_channels)
        e += convs(self.encoder_global_channels, c)[0] + 4 * (c + self.texture_dim) * max(self.encoder_global_channels)
        g, c = convs(self.generator_head_channels, self.structure_channels)
        g += convs(self.generator_up_channels, c)[0] * 2 + self.texture_dim * 4 * MAX_WIDTH
        d = convs(self.discriminator_channels, self.image_channels)[0]
        mapping = 2 * (self.mapping_dim * (self.structure_numel + self.num_expression + self.texture_dim + 1)
                       + self.mapping_layers * self.mapping_dim ** 2)
        return e + g + d + mapping

    @property
    def structure_size(self) -> int:
        return self.size >> (len(self.encoder_channels) - 1)

    @property
    def structure_numel(self) -> int:
        return self.structure_channels * self.structure_size ** 2

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> "ModelConfig":
        """Build from a JSON dict; unknown keys are an error so that typos do not pass silently."""
        if not isinstance(data, dict):
            raise InputError(f"a model config is a JSON object of named sizes, not {type(data).__name__}")
        known = {f.name for f in fields(cls)}
        unknown = set(data) - known
        if unknown:
            raise InputError(f"unknown config keys: {sorted(unknown)}")
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in data.items()})


CONFIGS: dict[str, ModelConfig] = {
    "paper": ModelConfig(),
    # For CPU training and everyday use: reads all 51 channels, about a quarter of the paper's compute.
    "small": ModelConfig(
        name="small", generator_head_channels=(64, 96), generator_up_channels=(96, 96, 64, 32, 16),
        discriminator_channels=(16, 32, 64, 128, 256, 256, 256), num_expression=51, mapping_dim=512,
        io_scale=10.0,
    ),
    # Interactive playback (the bundled default): thin high-resolution layers, where the paper's decoder
    # spends its time, a lighter texture branch in the encoder, and a 16 x 16 structure code (one downsampling
    # fewer) so that a sketched line keeps its place to a few pixels.
    "realtime": ModelConfig(
        name="realtime", encoder_channels=(8, 16, 32, 64, 128), encoder_global_channels=(256, 256),
        generator_head_channels=(48, 64), generator_up_channels=(64, 32, 16, 8),
        discriminator_channels=(16, 32, 64, 128, 256, 256, 256), num_expression=51, mapping_dim=256,
        io_scale=10.0,
    ),
    # For tests and smoke runs only: trains a step in well under a second on a CPU.
    "tiny": ModelConfig(
        name="tiny", encoder_channels=(4, 8, 8, 16, 16, 32), encoder_global_channels=(32, 32),
        structure_channels=4, texture_dim=16, generator_head_channels=(16, 16),
        generator_up_channels=(16, 16, 8, 8, 4), discriminator_channels=(4, 8, 8, 16, 16, 32, 32),
        num_expression=51, mapping_dim=64, io_scale=10.0,
    ),
}


def get_config(name: str) -> ModelConfig:
    """A named config; raises InputError listing the names there are."""
    try:
        return CONFIGS[name]
    except (KeyError, TypeError):
        raise InputError(f"unknown model config {name!r}; choose one of {sorted(CONFIGS)}") from None
