"""The SEMM networks, top to bottom: layers, encoder E, generator G, T_exp, T_age, discriminator D.

SEMM (Ling et al., ECCV 2022) builds on the Swapping Autoencoder (Park et al., 2020), whose layers come
from rosinality's stylegan2-pytorch: equalised learning rate, modulated convolutions with noise, blurred
resampling. Module and parameter names match the official checkpoint, so its state dict loads as it is.
Resampling filters (`upfirdn2d`) are plain torch ops here, with no CUDA extension to compile.
"""

from __future__ import annotations

import math
from collections import OrderedDict

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from .config import ModelConfig

SQRT2 = math.sqrt(2.0)


# ----------------------------------------------------------------------------- layers

def normalize(x: torch.Tensor) -> torch.Tensor:
    """L2-normalise along channels (per pixel for spatial codes), as the official `util.normalize`."""
    return x * torch.rsqrt(torch.sum(x ** 2, dim=1, keepdim=True) + 1e-8)


def leaky_relu_with_bias(x: torch.Tensor, bias: torch.Tensor) -> torch.Tensor:
    """StyleGAN2's fused bias + leaky ReLU (slope 0.2), scaled by sqrt(2) to keep the variance."""
    shape = (1, -1) + (1,) * (x.dim() - 2)
    return F.leaky_relu(x + bias.view(shape), 0.2) * SQRT2


class FusedLeakyReLU(nn.Module):
    def __init__(self, channels: int):
        super().__init__()
        self.bias = nn.Parameter(torch.zeros(channels))

    def forward(self, x):
        return leaky_relu_with_bias(x, self.bias)


class ScaledLeakyReLU(nn.Module):
    def forward(self, x):
        return F.leaky_relu(x, 0.2) * SQRT2


class Blur(nn.Module):
    """Pad, then filter every channel with a fixed blur kernel (upfirdn2d with up = down = 1).

    The kernel is separable: rows, then columns. For inference that runs as weighted sums of shifted
    views, much faster on a CPU than a depthwise convolution; with autograd on, as depthwise
    convolutions, whose backward pass is cheap. Traced for ONNX, as one depthwise convolution with the
    2-D kernel, which ONNX Runtime runs faster than the shifted sums.
    """

    def __init__(self, taps, pad: tuple[int, int], gain: float = 1.0, reflect: bool = False):
        super().__init__()
        total = float(sum(taps))
        self.taps = [t / total for t in reversed(taps)]  # flipped: upfirdn2d convolves, it does not correlate
        self.gain, self.pad, self.reflect = gain, pad, reflect

    def forward(self, x):
        p0, p1 = self.pad
        x = F.pad(x, (p0, p1, p0, p1), mode="reflect" if self.reflect else "constant")
        if torch.jit.is_tracing():
            c, n, k = int(x.shape[1]), len(self.taps), torch.tensor(self.taps, dtype=x.dtype)
            return F.conv2d(x, (k[:, None] * k[None, :] * self.gain).expand(c, 1, n, n), groups=c)
        if torch.is_grad_enabled():
            c, k = x.shape[1], torch.tensor(self.taps, dtype=x.dtype, device=x.device)
            x = F.conv2d(x, (k * self.gain).view(1, 1, -1, 1).repeat(c, 1, 1, 1), groups=c)
            return F.conv2d(x, k.view(1, 1, 1, -1).repeat(c, 1, 1, 1), groups=c)
        taps = self.taps
        n = len(taps)
        h, w = x.shape[2] - n + 1, x.shape[3] - n + 1
        rows = x[:, :, 0:h] * (taps[0] * self.gain)
        for i in range(1, n):
            rows.add_(x[:, :, i:i + h], alpha=taps[i] * self.gain)
        out = rows[..., 0:w] * taps[0]
        for i in range(1, n):
            out.add_(rows[..., i:i + w], alpha=taps[i])
        return out


class EqualConv2d(nn.Module):
    """Conv2d whose weights are stored N(0, 1) and scaled by 1/sqrt(fan_in) at run time."""

    def __init__(self, cin, cout, k, stride=1, padding=0, bias=True):
        super().__init__()
        self.weight = nn.Parameter(torch.randn(cout, cin, k, k))
        self.bias = nn.Parameter(torch.zeros(cout)) if bias else None
        self.scale = 1 / math.sqrt(cin * k * k)
        self.stride, self.padding = stride, padding

    def forward(self, x):
        return F.conv2d(x, self.weight * self.scale, self.bias, self.stride, self.padding)


class EqualLinear(nn.Module):
    """Linear layer with equalised learning rate; `lr_mul` slows it down (0.01 in the mapping MLPs)."""

    def __init__(self, din, dout, bias_init=0.0, lr_mul=1.0, activate=False):
        super().__init__()
        self.weight = nn.Parameter(torch.randn(dout, din) / lr_mul)
        self.bias = nn.Parameter(torch.full((dout,), float(bias_init)))
        self.scale, self.lr_mul, self.activate = lr_mul / math.sqrt(din), lr_mul, activate

    def forward(self, x):
        if self.activate:
            return leaky_relu_with_bias(F.linear(x, self.weight * self.scale), self.bias * self.lr_mul)
        return F.linear(x, self.weight * self.scale, self.bias * self.lr_mul)


class ConvLayer(nn.Sequential):
    """[Blur | reflection pad] -> EqualConv2d -> [bias + leaky ReLU]; stride 2 after a blur to downsample."""

    def __init__(self, cin, cout, k, downsample=False, blur=(1, 3, 3, 1), bias=True, activate=True,
                 pad=None, reflect=False):
        layers = []
        if downsample:
            p = (len(blur) - 2) + (k - 1) if pad is None else pad
            layers.append(("Blur", Blur(blur, ((p + 1) // 2, p // 2), reflect=reflect)))
            stride, padding = 2, 0
        else:
            stride, padding = 1, k // 2 if pad is None else pad
            if reflect:
                layers.append(("RefPad", nn.ReflectionPad2d(padding)))
                padding = 0
        layers.append(("Conv", EqualConv2d(cin, cout, k, stride, padding, bias=bias and not activate)))
        if activate:
            layers.append(("Act", FusedLeakyReLU(cout) if bias else ScaledLeakyReLU()))
        super().__init__(OrderedDict(layers))


class ResBlock(nn.Module):
    """Downsampling residual block of the encoder and the discriminator."""

    def __init__(self, cin, cout, blur=(1, 3, 3, 1), reflect=False):
        super().__init__()
        self.conv1 = ConvLayer(cin, cin, 3, reflect=reflect)
        self.conv2 = ConvLayer(cin, cout, 3, downsample=True, blur=blur, reflect=reflect)
        self.skip = ConvLayer(cin, cout, 1, downsample=True, blur=blur, activate=False, bias=False)

    def forward(self, x):
        return (self.conv2(self.conv1(x)) + self.skip(x)) / SQRT2


class ModulatedConv2d(nn.Module):
    """Convolution modulated by the texture code (the official 'new demodulation' variant).

    The style scales the input channels (normalised to unit RMS when demodulating) and the weight is
    demodulated on its own, so the weight does not depend on the style and batches share one convolution.
    """

    def __init__(self, cin, cout, k, style_dim, demodulate=True, upsample=False, blur=(1, 3, 3, 1)):
        super().__init__()
        self.weight = nn.Parameter(torch.randn(1, cout, cin, k, k))
        self.modulation = EqualLinear(style_dim, cin, bias_init=1.0)
        self.scale = 1 / math.sqrt(cin * k * k)
        self.demodulate, self.upsample, self.padding = demodulate, upsample, k // 2
        if upsample:  # transposed conv (stride 2) then blur: the official pad for k = 3, 4 taps is (1, 1)
            p = (len(blur) - 2) - (k - 1)
            self.blur = Blur(blur, ((p + 1) // 2 + 1, p // 2 + 1), gain=4.0)

    def conv_weight(self) -> torch.Tensor:
        w = self.weight[0] * self.scale
        if self.demodulate:
            w = w * torch.rsqrt(w.pow(2).sum([1, 2, 3], keepdim=True) + 1e-8)
        return w

    def forward(self, x, style):
        s = self.modulation(style)
        if self.demodulate:
            s = s * torch.rsqrt(s.pow(2).mean(1, keepdim=True) + 1e-8)
        w = self.conv_weight()
        if x.shape[0] == 1 and not torch.jit.is_tracing():  # one face: scale the weight's input channels
            # instead of the whole input (traced for ONNX, the weight stays a constant that it prepacks)
            w = w * s.view(1, -1, 1, 1)
        else:
            x = x * s[:, :, None, None]
        if self.upsample:
            return self.blur(F.conv_transpose2d(x, w.transpose(0, 1), stride=2))
        return F.conv2d(x, w, padding=self.padding)


class NoiseInjection(nn.Module):
    """Adds a learned multiple of a noise map. The map is fixed per model (set by the owner) so that
    equal inputs give equal outputs; with none set, fresh noise is drawn (training)."""

    def __init__(self):
        super().__init__()
        self.weight = nn.Parameter(torch.zeros(1))
        self.fixed_noise: torch.Tensor | None = None

    def forward(self, x):
        noise = self.fixed_noise
        if noise is None:
            noise = x.new_empty(x.shape[0], 1, *x.shape[2:]).normal_()
        return x + self.weight * noise.to(x.dtype)


class StyledConv(nn.Module):
    def __init__(self, cin, cout, k, style_dim, upsample=False, blur=(1, 3, 3, 1)):
        super().__init__()
        self.conv = ModulatedConv2d(cin, cout, k, style_dim, upsample=upsample, blur=blur)
        self.noise = NoiseInjection()
        self.activate = FusedLeakyReLU(cout)

    def forward(self, x, style):
        out = self.conv(x, style)
        if torch.is_grad_enabled() or self.noise.fixed_noise is None:
            return self.activate(self.noise(out))
        # inference: the same noise, bias and activation, in place
        out.add_(self.noise.weight * self.noise.fixed_noise).add_(self.activate.bias.view(1, -1, 1, 1))
        return F.leaky_relu_(out, 0.2).mul_(SQRT2)


class ToRGB(nn.Module):
    """Final 1x1 modulated conv to the output channels (no demodulation). The official module also
    owns an unused upsampling filter; its buffer is ignored when loading."""

    def __init__(self, cin, cout, style_dim):
        super().__init__()
        self.conv = ModulatedConv2d(cin, cout, 1, style_dim, demodulate=False)
        self.bias = nn.Parameter(torch.zeros(1, cout, 1, 1))

    def forward(self, x, style):
        return self.conv(x, style) + self.bias


# ----------------------------------------------------------------------------- encoder E

class Encoder(nn.Module):
    """Image [distance field, displacement] -> structure code (C x S x S; 8 x 8 x 8 in the paper) and texture code,
    both L2-normalised (structure per position, texture as a whole)."""

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        ch = cfg.encoder_channels
        self.FromRGB = ConvLayer(cfg.image_channels, ch[0], 1)
        self.DownToSpatialCode = nn.Sequential(OrderedDict(
            (f"ResBlockDownBy{2 ** i}", ResBlock(ch[i], ch[i + 1], blur=(1, 2, 1), reflect=True))
            for i in range(len(ch) - 1)))
        self.ToSpatialCode = nn.Sequential(
            ConvLayer(ch[-1], ch[-1], 1), ConvLayer(ch[-1], cfg.structure_channels, 1, activate=False))
        gl = (ch[-1],) + cfg.encoder_global_channels
        self.DownToGlobalCode = nn.Sequential(OrderedDict(
            (f"ConvLayerDownBy{2 ** (len(ch) - 1 + i)}",
             ConvLayer(gl[i], gl[i + 1], 3, downsample=True, blur=(1,), pad=0))
            for i in range(len(gl) - 1)))
        self.ToGlobalCode = nn.Sequential(EqualLinear(gl[-1], cfg.texture_dim))
        self.io_scale = cfg.io_scale

    def forward(self, x):
        mid = self.DownToSpatialCode(self.FromRGB(x * self.io_scale if self.io_scale != 1 else x))
        structure = self.ToSpatialCode(mid)
        texture = self.ToGlobalCode(self.DownToGlobalCode(mid).mean(dim=(2, 3)))
        return normalize(structure), normalize(texture)


# ----------------------------------------------------------------------------- generator G

class GeneratorModulation(nn.Module):
    """Scale and shift the structure code by the texture code, before any convolution."""

    def __init__(self, style_dim, channels):
        super().__init__()
        self.scale = EqualLinear(style_dim, channels)
        self.bias = EqualLinear(style_dim, channels)

    def forward(self, x, style):
        return x * self.scale(style)[:, :, None, None] + self.bias(style)[:, :, None, None]


class ResolutionPreservingResnetBlock(nn.Module):
    def __init__(self, cin, cout, style_dim):
        super().__init__()
        self.conv1 = StyledConv(cin, cout, 3, style_dim)
        self.conv2 = StyledConv(cout, cout, 3, style_dim)
        self.skip = ConvLayer(cin, cout, 1, activate=False, bias=False) if cin != cout else nn.Identity()

    def forward(self, x, style):
        return (self.skip(x) + self.conv2(self.conv1(x, style), style)) / SQRT2


class UpsamplingResnetBlock(nn.Module):
    def __init__(self, cin, cout, style_dim):
        super().__init__()
        self.conv1 = StyledConv(cin, cout, 3, style_dim, upsample=True)
        self.conv2 = StyledConv(cout, cout, 3, style_dim)
        self.skip = ConvLayer(cin, cout, 1) if cin != cout else nn.Identity()

    def forward(self, x, style):
        skip = F.interpolate(self.skip(x), scale_factor=2, mode="bilinear", align_corners=False)
        return (skip + self.conv2(self.conv1(x, style), style)) / SQRT2


class Generator(nn.Module):
    """Structure and texture codes -> [distance field, displacement] at 256 x 256.

    The distance-field channel is clamped to its valid range [-0.1, 0]; the displacement is free.
    """

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        sd = cfg.texture_dim
        self.SpatialCodeModulation = GeneratorModulation(sd, cfg.structure_channels)
        cin = cfg.structure_channels
        for i, cout in enumerate(cfg.generator_head_channels):
            self.add_module(f"HeadResnetBlock{i}", ResolutionPreservingResnetBlock(cin, cout, sd))
            cin = cout
        for j, cout in enumerate(cfg.generator_up_channels):
            self.add_module(f"UpsamplingResBlock{cfg.structure_size << (j + 1)}", UpsamplingResnetBlock(cin, cout, sd))
            cin = cout
        self.ToRGB = ToRGB(cin, cfg.image_channels, sd)
        self.io_scale = cfg.io_scale
        self.blocks = [m for n, m in self.named_children() if "ResnetBlock" in n or "ResBlock" in n]

    def noise_layers(self) -> list[NoiseInjection]:
        """The noise inputs in module order (the order of the official fixed-noise list)."""
        return [m for m in self.modules() if isinstance(m, NoiseInjection)]

    def forward(self, structure, texture):
        structure, texture = normalize(structure), normalize(texture)
        x = self.SpatialCodeModulation(structure, texture)
        for block in self.blocks:
            if isinstance(block, UpsamplingResnetBlock) and not torch.is_grad_enabled():
                x = x.contiguous(memory_format=torch.channels_last)  # oneDNN's fast layout for inference
            x = block(x, texture)
        out = self.ToRGB(x, texture)
        if self.io_scale != 1:
            out = out / self.io_scale
        return torch.cat([out[:, :1].clamp(-0.1, 0.0), out[:, 1:]], dim=1).contiguous()


# ----------------------------------------------------------------------------- T_exp and T_age

class MappingNetwork(nn.Module):
    """MLP that sees the condition at every layer: x <- lrelu(layer([x, condition])). As in the official
    file, the last layer is activated too."""

    def __init__(self, din, cond, hidden, dout, n_layers, lr_mul=0.01):
        super().__init__()
        dims = [din] + [hidden] * (n_layers - 1) + [dout]
        self.layers = nn.ModuleList(
            EqualLinear(dims[i] + cond, dims[i + 1], lr_mul=lr_mul, activate=True)
            for i in range(n_layers))

    def forward(self, x, condition):
        for layer in self.layers:
            x = layer(torch.cat([x, condition], dim=1))
        return x


class ExpressionTransform(nn.Module):
    """T_exp: moves the structure code to a target expression, as a residual: s + MLP(s, expression)."""

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        n = cfg.structure_numel
        self.mapping = MappingNetwork(n, cfg.num_expression, cfg.mapping_dim, n, cfg.mapping_layers)

    def forward(self, structure, expression):
        delta = self.mapping(structure.flatten(1), expression)
        return structure + delta.view_as(structure)


class AgeTransform(nn.Module):
    """T_age: moves both codes to a target age (network value (years - 16) / 52), as residuals."""

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        n = cfg.structure_numel
        self.mapping = MappingNetwork(n, 1, cfg.mapping_dim, n, cfg.mapping_layers)
        self.mapping_global = MappingNetwork(cfg.texture_dim, 1, cfg.mapping_dim, cfg.texture_dim,
                                             cfg.mapping_layers)

    def forward(self, structure, texture, age):
        age = age.view(-1, 1)
        structure = structure + self.mapping(structure.flatten(1), age).view_as(structure)
        return structure, texture + self.mapping_global(texture, age)


# ----------------------------------------------------------------------------- discriminator D

class StyleGAN2Discriminator(nn.Module):
    def __init__(self, cfg: ModelConfig):
        super().__init__()
        ch = cfg.discriminator_channels
        convs = [("0", ConvLayer(cfg.image_channels, ch[0], 1))]
        convs += [(str(i + 1), ResBlock(ch[i], ch[i + 1])) for i in range(len(ch) - 1)]
        self.convs = nn.Sequential(OrderedDict(convs))
        self.final_conv = ConvLayer(ch[-1], ch[-1], 3)
        side = cfg.size >> (len(ch) - 1)
        self.final_linear = nn.Sequential(
            EqualLinear(ch[-1] * side * side, ch[-1], activate=True), EqualLinear(ch[-1], cfg.num_logits))


class Discriminator(nn.Module):
    """Multi-head D: one logit per key expression (20) and age group (7); also returns the per-block
    features that the feature-matching reconstruction loss compares."""

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        self.stylegan2_D = StyleGAN2Discriminator(cfg)
        self.register_buffer("age_cluster", torch.linspace(0, 1, cfg.num_logits - 20))

    def forward(self, x) -> tuple[torch.Tensor, list[torch.Tensor]]:
        d = self.stylegan2_D
        features = []
        for block in d.convs:
            x = block(x)
            features.append(x)
        x = d.final_conv(x)
        features.append(x)
        return d.final_linear(x.flatten(1)), features


# ----------------------------------------------------------------------------- the whole model

class SEMM(nn.Module):
    """E, G, TExp, TAge (and D for training) under the official top-level names."""

    def __init__(self, cfg: ModelConfig, with_discriminator: bool = False):
        super().__init__()
        self.cfg = cfg
        self.E = Encoder(cfg)
        self.G = Generator(cfg)
        self.TExp = ExpressionTransform(cfg)
        self.TAge = AgeTransform(cfg)
        if with_discriminator:
            self.D = Discriminator(cfg)


class Inference:
    """A SEMM's E, G, T_exp and T_age on numpy arrays (batch 1), without autograd: `DetailModel`'s torch
    backend. `onnx_graphs.OnnxNetworks` is the ONNX Runtime one, with the same methods."""

    backend = "torch"

    def __init__(self, net: SEMM):
        self.net, self.cfg = net.eval().requires_grad_(False), net.cfg
        self._noise_layers = net.G.noise_layers()

    def set_noise(self, maps: list[np.ndarray]) -> None:
        for layer, m in zip(self._noise_layers, maps):
            layer.fixed_noise = torch.from_numpy(m)

    @torch.inference_mode()
    def encode(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        structure, texture = self.net.E(torch.from_numpy(x))
        return structure.numpy(), texture.numpy()

    @torch.inference_mode()
    def expression(self, structure: np.ndarray, condition: np.ndarray) -> np.ndarray:
        return self.net.TExp(torch.from_numpy(structure), torch.from_numpy(condition)).numpy()

    @torch.inference_mode()
    def age(self, structure: np.ndarray, texture: np.ndarray, age: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        s, t = self.net.TAge(torch.from_numpy(structure), torch.from_numpy(texture), torch.from_numpy(age))
        return s.numpy(), t.numpy()

    @torch.inference_mode()
    def generate(self, structure: np.ndarray, texture: np.ndarray) -> np.ndarray:
        return self.net.G(torch.from_numpy(structure), torch.from_numpy(texture))[0].numpy()
