"""Report: a face basis' frame error (mm, max over every pixel / RMS over the face) against the model, by K.

    .venv/bin/python scripts/bench/basis_error.py [--seed 3] [--size 512] [--samples 64] [--fit-samples 200]
        [--official bundled|random]

The bundled model with a generated face at --size: its change model is exactly linear, so all 52 components
are exact and fewer trade error for textures. The official-checkpoint path (no change model: the networks'
change, fitted by least squares at --fit-samples inputs) on the bundled networks without their change model,
or on seeded random `small` networks; "change itself" is the error of showing no change at all.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

import numpy as np  # noqa: E402

from semm_model import DetailModel  # noqa: E402
from semm_model.face_basis import N_INPUTS, FaceBasis  # noqa: E402
from semm_model.identity import IdentityMaps  # noqa: E402

KS = (4, 8, 12, 16, N_INPUTS)


def rows(label: str, model: DetailModel, code, bases: dict, samples: int) -> None:
    """One table row per basis (K -> basis), the errors at every size the code has."""
    for k, basis in bases.items():
        cells = "  ".join(f"{e['max_mm']:9.3g} {e['rms_mm']:9.3g}" for e in basis.error(model, code, samples).values())
        print(f"{label:<30} {k:>13}  {cells}", flush=True)


def nothing(code) -> FaceBasis:
    """A basis of no change: its error is the change itself."""
    return FaceBasis(np.zeros((3, 256, 256)), np.zeros((1, 3, 256, 256)), np.zeros((1, N_INPUTS)), code.age)


def truncations(basis: FaceBasis) -> dict:
    return {("all" if k == N_INPUTS else k): basis.truncated(k) for k in KS}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=3, help="the generated face")
    parser.add_argument("--size", type=int, default=512, help="the face's detail size (256: none)")
    parser.add_argument("--samples", type=int, default=64, help="random expressions and ages (20..70) measured")
    parser.add_argument("--fit-samples", type=int, default=200, help="the least-squares path's fitted inputs")
    parser.add_argument("--official", choices=("bundled", "random"), default="bundled",
                        help="networks for the least-squares path: the bundled ones, or random `small`")
    args = parser.parse_args(argv)
    model = DetailModel.load()
    code = model.encode_identity(IdentityMaps.generated(args.seed, size=args.size))
    start = time.perf_counter()
    basis = FaceBasis.from_code(model, code)
    print(f"face seed {args.seed}, detail {code.size}, {args.samples} samples; exact basis in "
          f"{time.perf_counter() - start:.1f} s, {len(basis.textures())} textures for all {N_INPUTS}")
    sizes = "  ".join(f"max@{s:<5}   rms@{s:<5}" for s in ((256, code.size) if code.detail is not None else (256,)))
    print(f"{'path':<30} {'K':>13}  {sizes}   (mm)")
    rows("change model (exact)", model, code, {"change itself": nothing(code), **truncations(basis)}, args.samples)
    nets = model.with_change_model(None) if args.official == "bundled" else DetailModel.random("small")
    face = nets.encode_identity(IdentityMaps.generated(args.seed))  # the networks see the 256 map
    start = time.perf_counter()
    fitted = FaceBasis.from_code(nets, face, samples=args.fit_samples)
    print(f"least squares ({args.official} networks): fitted at {args.fit_samples} inputs in "
          f"{time.perf_counter() - start:.1f} s")
    rows(f"least squares ({args.official})", nets, face, {"change itself": nothing(face), **truncations(fitted)},
         args.samples)
    return 0


if __name__ == "__main__":
    sys.exit(main())
