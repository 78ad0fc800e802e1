"""Training: `python -m semm_model.training.train --out DIR [--config realtime] [--steps N] [--data DIR] ...`

The paper's objective (reconstruction with feature matching on D's features and the distance-field loss,
a multi-head adversarial loss with R1, structure mixing, the age cycle) plus direct supervision wherever
procedural data knows the truth: the same face at another expression, at another age, with a line added
or removed. CPU by default; several GPUs with `torchrun --nproc_per_node N -m semm_model.training.train ...`
(DistributedDataParallel). Resumable (`--resume`), and a seed reproduces a run.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import torch.distributed as dist
import torch.nn.functional as F
from scipy import ndimage
from torch import nn
from tqdm import tqdm

from .. import vocabulary
from ..net.config import get_config
from ..maps.distance_field import distance_field
from ..errors import SEMMError
from ..maps.line_edit import smooth_edited
from ..model import DetailModel
from ..net.networks import SEMM
from ..input_checks import checked
from ..teacher import procedural
from ..teacher.expressions import random_expression
from ..teacher.sampling import sample_identity
from ..maps.wrinkle_lines import extract_lines
from .facescape import FaceScapeFolder


@dataclass
class TrainConfig:
    """Everything that defines a training run; saved beside its checkpoints."""

    out: str = "out/train"
    config: str = "realtime"
    data: str = "procedural"  # or a FaceScape-format folder
    steps: int = 2000
    batch: int = 4
    lr: float = 0.002
    beta1: float = 0.0  # Adam's beta1: 0 as the official GAN training; 0.9 suits short supervised CPU runs
    mapping_lr_mult: float = 20.0  # T_exp / T_age layers have lr_mul 0.01; speed them up for short runs
    seed: int = 0
    w_recon: float = 1.0  # L1 + gradient L1 on the displacement, and the distance-field channel
    w_edit: float = 1.0  # procedural/real pairs: expression, age and line edits against the true map
    w_feature_match: float = 1.0  # L1 between D's features of the reconstruction and the input
    w_adv: float = 0.05  # 0 turns D off entirely (much faster on a CPU)
    w_line_focus: float = 4.0  # L1 where a line edit changed the map: makes the model follow edited lines
    w_cycle: float = 0.1  # age cycle on the codes
    r1: float = 1.0
    extracted_lines: float = 0.5  # share of inputs whose lines come from `extract_lines`, as at run time
    smoothed_line_edits: float = 0.5  # share of line edits encoded as `encode_line_edit` does (line_edit.py)
    save_every: int = 250
    time_limit_min: float = 0.0  # stop (and save) after this many minutes; 0 = no limit
    threads: int = 0  # CPU threads for torch; 0 = torch's default (all cores)

    def __post_init__(self) -> None:
        """Every number checked before anything is built (`input_checks.checked`): --batch 0 or --steps -5 is one
        sentence, not a traceback from deep inside torch."""
        limits = {"steps": (1, 10**9), "batch": (1, 4096), "save_every": (1, 10**9), "threads": (0, 1024),
                  "seed": (0, 2**32 - 1)}
        shares = {"beta1": 0.999, "extracted_lines": 1.0, "smoothed_line_edits": 1.0}
        for f in dataclasses.fields(self):
            value, flag = getattr(self, f.name), "--" + f.name.replace("_", "-")
            if f.name in limits:
                setattr(self, f.name, checked(value, flag, *limits[f.name], integer=True))
            elif f.name in shares:
                setattr(self, f.name, checked(value, flag, 0.0, shares[f.name]))
            elif f.name == "lr":
                self.lr = checked(value, flag, hi=1.0, positive=True)
            elif isinstance(f.default, float):
                setattr(self, f.name, checked(value, flag, 0.0, 1e6))


# ----------------------------------------------------------------------------- data

class ProceduralPairs:
    """Batches of exact pairs from the procedural generator (semm_model.teacher.procedural)."""

    def __init__(self, cfg: TrainConfig):
        self.p, self.cfg = procedural, cfg

    def batch(self, rng: np.random.Generator) -> dict[str, torch.Tensor]:
        p, rows = self.p, []
        for _ in range(self.cfg.batch):
            face = sample_identity(rng)
            e1 = np.zeros(51, np.float32) if rng.random() < 0.5 else random_expression(rng)
            e2 = random_expression(rng)
            a1 = float(rng.uniform(18, 75))
            a2 = a1 if rng.random() < 0.3 else float(rng.uniform(18, 75))
            d1, l1 = p.render(face, e1, a1)
            d_exp, l_exp = p.render(face, e2, a1)
            d_age, l_age = p.render(face, e2, a2)
            edited = p.with_line_edit(face, rng)
            d_line, l_line = p.render(edited, e1, a1)
            seen = extract_lines(d1) if rng.random() < self.cfg.extracted_lines else l1
            line_d = smooth_edited(d1, l1, l_line) if rng.random() < self.cfg.smoothed_line_edits else d1
            rows.append(dict(
                x=_image(seen, d1), x_true=_image(l1, d1), e1=e1, a1=a1, e2=e2, a2=a2,
                target_exp=_image(l_exp, d_exp), target_age=_image(l_age, d_age),
                line_input=_image(l_line, line_d), target_line=_image(l_line, d_line),
                line_change=_changed(d1, d_line)))
        return _stack(rows)


class RealPairs:
    """Batches from a FaceScape-format folder: the same subject at two key expressions."""

    def __init__(self, cfg: TrainConfig):
        self.folder, self.cfg = FaceScapeFolder(cfg.data), cfg
        self.items = [(s, e) for s in self.folder.subjects for e in self.folder.expressions(s)]
        if not self.items:
            raise SEMMError(f"{cfg.data}: no displacement maps found")

    def batch(self, rng: np.random.Generator) -> dict[str, torch.Tensor]:
        f, rows = self.folder, []
        for _ in range(self.cfg.batch):
            subject, e1 = self.items[rng.integers(len(self.items))]
            exprs = f.expressions(subject)
            e2 = exprs[rng.integers(len(exprs))]
            age = f.age(subject)
            age = 30.0 if age is None else float(age)  # unknown ages: a typical adult age for the age heads
            x1 = _image(f.lines(subject, e1), f.displacement(subject, e1))
            x2 = _image(f.lines(subject, e2), f.displacement(subject, e2))
            rows.append(dict(x=x1, x_true=x1, e1=vocabulary.key_expression(e1), a1=age,
                             e2=vocabulary.key_expression(e2), a2=age, target_exp=x2, target_age=x2))
        return _stack(rows)


def _image(lines, displacement) -> np.ndarray:
    return np.stack([distance_field(lines), displacement]).astype(np.float32)


def _changed(before: np.ndarray, after: np.ndarray, threshold: float = 0.01) -> np.ndarray:
    """Where a line edit changed the map (grown by 3 px): the pixels the edit loss looks at closely."""
    return ndimage.binary_dilation(np.abs(after - before) > threshold, iterations=3)[None].astype(np.float32)


def _stack(rows: list[dict]) -> dict[str, torch.Tensor]:
    return {k: torch.as_tensor(np.stack([np.asarray(r[k], np.float32) for r in rows])) for k in rows[0]}


# ----------------------------------------------------------------------------- losses

def _gaussian(x: torch.Tensor, sigma: float) -> torch.Tensor:
    r = int(3 * sigma + 0.5)
    k = torch.exp(-torch.arange(-r, r + 1, dtype=x.dtype, device=x.device) ** 2 / (2 * sigma ** 2))
    k = (k / k.sum()).view(1, 1, -1)
    c = x.shape[1]
    x = F.conv2d(F.pad(x, (0, 0, r, r), mode="reflect"), k[..., None].expand(c, 1, -1, 1), groups=c)
    return F.conv2d(F.pad(x, (r, r, 0, 0), mode="reflect"), k[:, :, None].expand(c, 1, 1, -1), groups=c)


def image_l1(pred: torch.Tensor, target: torch.Tensor, w_lines: float = 4.0) -> torch.Tensor:
    """The reconstruction loss of one image pair, in three parts:

    - the distance-field channel (lines), weighted up: it is what the structure code must carry;
    - the displacement lightly low-passed (sigma 1 px), with its gradients (wrinkles are edges): pore-level
      noise cannot come back from 576 numbers, and in plain L1 it would drown the learnable structure;
    - the local high-frequency energy (8 px cells): where the skin is rough and wrinkled, without asking
      for its exact phase, so the generator keeps texture instead of settling on a smooth mean.
    """
    lines = (pred[:, :1] - target[:, :1]).abs().mean()
    d, t = _gaussian(pred[:, 1:], 1.0), _gaussian(target[:, 1:], 1.0)
    grad = (d.diff(dim=2) - t.diff(dim=2)).abs().mean() + (d.diff(dim=3) - t.diff(dim=3)).abs().mean()
    energy = lambda x: F.avg_pool2d((x - _gaussian(x, 2.0)) ** 2, 8).add(1e-8).sqrt()  # noqa: E731
    texture = (energy(pred[:, 1:]) - energy(target[:, 1:])).abs().mean()
    return w_lines * lines + (d - t).abs().mean() + grad + texture


def discriminator_heads(expressions: torch.Tensor, ages: torch.Tensor) -> torch.Tensor:
    """Indices of D's two heads per sample: the nearest key expression (0..19), the age group (20..)."""
    keys = torch.as_tensor(np.stack(list(vocabulary.KEY_EXPRESSIONS.values()))).to(expressions)
    exp_head = torch.cdist(expressions, keys).argmin(dim=1)
    age_head = 20 + torch.tensor([vocabulary.age_group(float(a)) for a in ages], device=expressions.device)
    return torch.stack([exp_head, age_head], dim=1)


def d_logits(net: SEMM, x: torch.Tensor, heads: torch.Tensor):
    logits, features = net.D(x)
    return logits.gather(1, heads), features


class Objective(nn.Module):
    """All losses of one step, as one module so DistributedDataParallel can wrap it.

    `forward(batch, "generator")` trains E, G, T_exp, T_age; `forward(batch, "discriminator", fake)` trains D.
    """

    def __init__(self, net: SEMM, cfg: TrainConfig):
        super().__init__()
        self.net, self.cfg = net, cfg

    def forward(self, b: dict, part: str, fake: torch.Tensor | None = None):
        return self.generator(b) if part == "generator" else self.discriminator(b, fake)

    def generator(self, b: dict):
        net, cfg = self.net, self.cfg
        s, t = net.E(b["x"])
        recon = net.G(s, t)
        s_exp = net.TExp(s, self.condition(b["e2"]))
        edit_exp = net.G(s_exp, t)
        losses = {"recon": image_l1(recon, b["x_true"]), "edit_exp": image_l1(edit_exp, b["target_exp"])}
        s_age, t_age = net.TAge(s_exp, t, age_value(b["a2"]))
        if "target_line" in b:
            losses["edit_age"] = image_l1(net.G(s_age, t_age), b["target_age"])
            s_l, t_l = net.E(b["line_input"])
            edited = net.G(s_l, t_l)
            losses["edit_line"] = image_l1(edited, b["target_line"])
            focus = b["line_change"]
            gap = (_gaussian(edited[:, 1:], 1.0) - _gaussian(b["target_line"][:, 1:], 1.0)).abs()
            losses["line_focus"] = (gap * focus).sum() / focus.sum().clamp(min=1.0)
        s_back, t_back = net.TAge(s_age, t_age, age_value(b["a1"]))
        losses["cycle"] = (s_back - s_exp).abs().mean() + (t_back - t).abs().mean()
        total = cfg.w_recon * losses["recon"] + cfg.w_cycle * losses["cycle"]
        total = total + cfg.w_line_focus * losses.get("line_focus", 0.0)
        total = total + cfg.w_edit * sum(v for k, v in losses.items() if k.startswith("edit"))
        if cfg.w_adv > 0:
            heads = discriminator_heads(b["e2"], b["a2"])
            mixed = net.G(s_exp, t.roll(1, dims=0))  # structure mixing: another face's texture
            fake_logits, _ = d_logits(net, torch.cat([edit_exp, mixed]), heads.repeat(2, 1))
            losses["adv_g"] = F.softplus(-fake_logits).mean()
            _, f_recon = net.D(recon)
            with torch.no_grad():
                _, f_real = net.D(b["x_true"])
            losses["feature_match"] = sum((a - r).abs().mean() for a, r in zip(f_recon, f_real)) / len(f_real)
            total = total + cfg.w_adv * losses["adv_g"] + cfg.w_feature_match * losses["feature_match"]
        return total, losses, edit_exp.detach()

    def discriminator(self, b: dict, fake: torch.Tensor):
        heads = discriminator_heads(b["e2"], b["a2"])
        real = b["target_exp"].detach().requires_grad_(True)
        real_logits, _ = d_logits(self.net, real, heads)
        fake_logits, _ = d_logits(self.net, fake, heads)
        loss = F.softplus(-real_logits).mean() + F.softplus(fake_logits).mean()
        losses = {"adv_d": loss}
        if self.cfg.r1 > 0:
            grad, = torch.autograd.grad(real_logits.sum(), real, create_graph=True)
            losses["r1"] = grad.pow(2).flatten(1).sum(1).mean()
            loss = loss + self.cfg.r1 * 0.5 * losses["r1"]
        return loss, losses, None

    def condition(self, e51: torch.Tensor) -> torch.Tensor:
        if self.net.cfg.num_expression == len(vocabulary.PAPER_COLUMNS):
            return e51[:, list(vocabulary.PAPER_COLUMNS)]
        return e51


def age_value(years: torch.Tensor) -> torch.Tensor:
    return (years - vocabulary.AGE_MIN) / vocabulary.AGE_SPAN


class Trainer:
    def __init__(self, cfg: TrainConfig):
        self.cfg = cfg
        self.rank = int(os.environ.get("RANK", 0))
        self.world = int(os.environ.get("WORLD_SIZE", 1))
        self.device = torch.device(f"cuda:{int(os.environ.get('LOCAL_RANK', 0))}" if torch.cuda.is_available()
                                   else "cpu")
        if "WORLD_SIZE" in os.environ and not dist.is_initialized():
            dist.init_process_group("nccl" if self.device.type == "cuda" else "gloo")
        if cfg.threads > 0:
            torch.set_num_threads(cfg.threads)
        torch.manual_seed(cfg.seed)
        self.model_cfg = get_config(cfg.config)
        self.net = SEMM(self.model_cfg, with_discriminator=cfg.w_adv > 0).to(self.device)
        self.objective = Objective(self.net, cfg)
        if dist.is_initialized():
            self.objective = nn.parallel.DistributedDataParallel(self.objective, find_unused_parameters=True)
        mapping = [p for n, p in self.net.named_parameters() if n.startswith(("TExp.", "TAge."))]
        others = [p for n, p in self.net.named_parameters() if not n.startswith(("TExp.", "TAge.", "D."))]
        self.opt_g = torch.optim.Adam([{"params": others}, {"params": mapping, "lr": cfg.lr * cfg.mapping_lr_mult}],
                                      lr=cfg.lr, betas=(cfg.beta1, 0.99))
        self.opt_d = (torch.optim.Adam(self.net.D.parameters(), lr=cfg.lr, betas=(cfg.beta1, 0.99))
                      if cfg.w_adv > 0 else None)
        self.step = 0
        self.data = ProceduralPairs(cfg) if cfg.data == "procedural" else RealPairs(cfg)
        self.out = Path(cfg.out)

    def train_step(self, b: dict) -> dict[str, float]:
        """One generator update and, with the adversarial loss on, one discriminator update."""
        if self.opt_d is not None:
            self.net.D.requires_grad_(False)
        total, logs, fake = self.objective(b, "generator")
        self.opt_g.zero_grad(set_to_none=True)
        total.backward()
        self.opt_g.step()
        if self.opt_d is not None:
            self.net.D.requires_grad_(True)
            loss, d_logs, _ = self.objective(b, "discriminator", fake)
            self.opt_d.zero_grad(set_to_none=True)
            loss.backward()
            self.opt_d.step()
            logs.update(d_logs)
        return {k: float(v.detach()) for k, v in logs.items()}

    # ------------------------------------------------------------------ checkpoints
    def save(self) -> None:
        if self.rank != 0:
            return
        self.out.mkdir(parents=True, exist_ok=True)
        state = {"step": self.step, "net": self.net.state_dict(), "opt_g": self.opt_g.state_dict(),
                 "opt_d": self.opt_d.state_dict() if self.opt_d else {}, "train_config": dataclasses.asdict(self.cfg)}
        tmp = self.out / ".train_state.pt.tmp"
        torch.save(state, tmp)
        os.replace(tmp, self.out / "train_state.pt")
        self.export(self.out / "model.safetensors")

    def export(self, path: Path) -> Path:
        net = SEMM(self.model_cfg)
        net.load_state_dict({k: v for k, v in self.net.state_dict().items() if not k.startswith("D.")})
        model = DetailModel(net, noise_seed=self.cfg.seed)
        return model.save(path, info={
            "training": f"{self.cfg.data}, {self.step} steps, batch {self.cfg.batch}, seed {self.cfg.seed}",
            "train_config": dataclasses.asdict(self.cfg), "noise_seed": self.cfg.seed})

    def resume(self) -> bool:
        path = self.out / "train_state.pt"
        if not path.is_file():
            return False
        try:
            state = torch.load(path, map_location=self.device, weights_only=True)
            saved = TrainConfig(**state["train_config"])
        except Exception as exc:  # torch reports a truncated file in its own error types
            raise SEMMError(f"{path} cannot be read ({type(exc).__name__}: {str(exc).splitlines()[0][:120]}); "
                            "delete it to start afresh, or resume from a good copy") from None
        if saved.config != self.cfg.config:
            raise SEMMError(f"{path} trains config {saved.config!r}, not {self.cfg.config!r}; use another --out")
        self.net.load_state_dict(state["net"])
        self.opt_g.load_state_dict(state["opt_g"])
        if self.opt_d and state["opt_d"]:
            self.opt_d.load_state_dict(state["opt_d"])
        self.step = int(state["step"])
        return True

    # ------------------------------------------------------------------ loop
    def run(self) -> Path:
        cfg, start = self.cfg, time.monotonic()
        bar = tqdm(total=cfg.steps, initial=self.step, disable=self.rank != 0, desc="train", dynamic_ncols=True)
        while self.step < cfg.steps:
            rng = np.random.default_rng([cfg.seed, self.rank, self.step])  # the same batches after a resume
            torch.manual_seed(cfg.seed * 1_000_003 + self.rank * 7919 + self.step)
            b = {k: v.to(self.device) for k, v in self.data.batch(rng).items()}
            self.net.train()
            logs = self.train_step(b)
            self.step += 1
            bar.update(1)
            bar.set_postfix({k: f"{v:.3g}" for k, v in logs.items() if k in ("recon", "edit_exp", "edit_age", "adv_d")})
            if self.rank == 0:
                with open(self.out / "log.jsonl", "a") as f:
                    f.write(json.dumps({"step": self.step, "time_s": round(time.monotonic() - start, 1), **logs}) + "\n")
            out_of_time = cfg.time_limit_min > 0 and time.monotonic() - start > cfg.time_limit_min * 60
            if self.step % cfg.save_every == 0 or self.step == cfg.steps or out_of_time:
                self.save()
            if out_of_time:
                break
        bar.close()
        return self.out / "model.safetensors"


def parse_args(argv=None) -> tuple[TrainConfig, bool]:
    p = argparse.ArgumentParser(prog="python -m semm_model.training.train", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    for f in dataclasses.fields(TrainConfig):
        p.add_argument(f"--{f.name.replace('_', '-')}", type=type(f.default), default=f.default)
    p.add_argument("--resume", action="store_true", help="continue from OUT/train_state.pt if it exists")
    args = vars(p.parse_args(argv))
    resume = args.pop("resume")
    return TrainConfig(**args), resume


def main(argv=None) -> int:
    try:
        cfg, resume = parse_args(argv)
        get_config(cfg.config)
        trainer = Trainer(cfg)
        trainer.out.mkdir(parents=True, exist_ok=True)
        if resume and trainer.resume() and trainer.rank == 0:
            print(f"resumed {cfg.out} at step {trainer.step}", file=sys.stderr)
        (trainer.out / "train_config.json").write_text(json.dumps(dataclasses.asdict(cfg), indent=2))
        path = trainer.run()
    except (SEMMError, ValueError, OSError) as exc:
        print(f"train: {exc}", file=sys.stderr)
        return 2
    finally:
        if dist.is_initialized():
            dist.destroy_process_group()
    if int(os.environ.get("RANK", 0)) == 0:
        print(f"model written to {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
