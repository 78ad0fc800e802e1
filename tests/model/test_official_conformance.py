"""An official-format SEMM checkpoint loads by name and reproduces the official implementation's outputs."""

import numpy as np
import pytest
import torch

from semm_model import DetailModel
from semm_model.net.config import CONFIGS
from semm_model.net.networks import SEMM
from semm_model.vocabulary import key_expression

from helpers import shared

TOL = 1e-4


@pytest.fixture(scope="module")
def reference():
    ref = shared("official_reference")
    io = np.load(ref / "official_io.npz")
    model = DetailModel.load(ref / "official_format_random_init.pth")
    model.set_noise([io[f"noise_{i:02d}"] for i in range(14)])
    return model, io


def _codes(model, io):
    return [model.encode(io["x"][i, 1], distance_field=io["x"][i, 0]) for i in range(2)]


def test_official_file_is_recognised_as_the_paper_architecture(reference):
    model, _ = reference
    assert model.config == CONFIGS["paper"]
    assert model.info["format"] == "official-semm"


def test_encode_matches_official(reference):
    model, io = reference
    for i, code in enumerate(_codes(model, io)):
        assert np.abs(code.structure - io["structure"][i]).max() < TOL
        assert np.abs(code.texture - io["texture"][i]).max() < TOL


def test_decode_matches_official_both_channels(reference):
    model, io = reference
    for i, code in enumerate(_codes(model, io)):
        df, disp = model.generate(code)
        assert np.abs(df - io["out"][i, 0]).max() < TOL
        assert np.abs(disp - io["out"][i, 1]).max() < TOL
        assert np.array_equal(model.decode(code), disp)
        assert df.min() >= -0.1 and df.max() <= 0.0  # the distance-field channel is clamped


def test_expression_edit_matches_official_smile(reference):
    model, io = reference
    smile = np.zeros(51, np.float32)
    smile[[30, 31]] = 0.6  # MouthSmile_L/R in FaceScape order
    assert np.array_equal(smile, key_expression("smile"))
    for i, code in enumerate(_codes(model, io)):
        edited = model.edit(code, expression=smile)
        assert np.abs(edited.structure - io["structure_smile"][i]).max() < TOL
        assert np.array_equal(edited.texture, code.texture)  # T_exp leaves the texture alone
        assert np.abs(model.decode(edited) - io["out_smile"][i, 1]).max() < TOL
    # names work as well as vectors
    by_name = model.edit(_codes(model, io)[0], expression={"mouthSmileLeft": 0.6, "MouthSmile_R": 0.6})
    assert np.abs(by_name.structure - io["structure_smile"][0]).max() < TOL


def test_age_edit_matches_official_16_and_68_years(reference):
    model, io = reference
    for i, (code, years) in enumerate(zip(_codes(model, io), (16, 68))):
        edited = model.edit(code, age=years)
        assert np.abs(edited.structure - io["structure_age"][i]).max() < TOL
        assert np.abs(edited.texture - io["texture_age"][i]).max() < TOL
        assert np.abs(model.decode(edited) - io["out_age"][i, 1]).max() < TOL


def _full_official_state(tmp_path):
    """A full official checkpoint, D.* and lpips_loss.* included, built from the published key shapes."""
    ref = shared("official_reference")
    state = torch.load(ref / "official_format_random_init.pth", weights_only=True)
    g = torch.Generator().manual_seed(0)
    for line in (ref / "state_dict_keys.txt").read_text().splitlines():
        key, shape, _ = line.split("\t")
        if key not in state:
            state[key] = torch.randn(eval(shape), generator=g)
    state["lpips_loss.net.slice1.0.weight"] = torch.randn(64, 3, 11, 11, generator=g)
    state["lpips_loss.lin0.model.1.weight"] = torch.randn(1, 64, 1, 1, generator=g)
    path = tmp_path / "latest_checkpoint.pth"
    torch.save(state, path)
    return path, state


def test_full_official_checkpoint_loads_ignoring_training_only_keys(tmp_path, reference):
    path, state = _full_official_state(tmp_path)
    assert any(k.startswith("D.") for k in state) and any(k.startswith("lpips_loss.") for k in state)
    model = DetailModel.load(path)
    base, io = reference
    model.set_noise([io[f"noise_{i:02d}"] for i in range(14)])
    code = model.encode(io["x"][0, 1], distance_field=io["x"][0, 0])
    assert np.abs(model.decode(code) - io["out"][0, 1]).max() < TOL


def test_our_discriminator_has_the_official_keys_and_shapes(tmp_path):
    _, state = _full_official_state(tmp_path)
    net = SEMM(CONFIGS["paper"], with_discriminator=True)
    ours = {k: tuple(v.shape) for k, v in net.state_dict().items() if k.startswith("D.")}
    theirs = {k: tuple(v.shape) for k, v in state.items() if k.startswith("D.") and not k.endswith("kernel")}
    assert ours == theirs
    net.D.load_state_dict({k[2:]: state[k] for k in ours})
    logits, features = net.D(torch.zeros(1, 2, 256, 256))
    assert logits.shape == (1, 27) and len(features) == 8
