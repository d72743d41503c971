"""The KaliCalib network: shapes, parameter count, torchvision key loading, checkpoints."""

import warnings

import pytest
import torch

from kalicalib.errors import InputError
from kalicalib.network.model import (
    KaliCalibNet,
    NetConfig,
    NonLocalBlock,
    count_parameters,
)
from kalicalib.network.weights import (
    build_model,
    load_checkpoint,
    load_pretrained_encoder,
    save_release,
)

TINY = NetConfig(n_channels=6, width=8)


def torchvision_resnet18_state_dict() -> dict:
    """A state dict in torchvision's resnet18 layout, written from its documented names."""
    state = {}

    def bn(prefix, n):
        state[f"{prefix}.weight"] = torch.rand(n)
        state[f"{prefix}.bias"] = torch.rand(n)
        state[f"{prefix}.running_mean"] = torch.rand(n)
        state[f"{prefix}.running_var"] = torch.rand(n) + 0.5
        state[f"{prefix}.num_batches_tracked"] = torch.tensor(7)

    state["conv1.weight"] = torch.randn(64, 3, 7, 7)
    bn("bn1", 64)
    in_ch = 64
    for stage, out_ch in enumerate((64, 128, 256, 512), start=1):
        for block in range(2):
            p = f"layer{stage}.{block}"
            state[f"{p}.conv1.weight"] = torch.randn(out_ch, in_ch if block == 0 else out_ch, 3, 3)
            bn(f"{p}.bn1", out_ch)
            state[f"{p}.conv2.weight"] = torch.randn(out_ch, out_ch, 3, 3)
            bn(f"{p}.bn2", out_ch)
            if block == 0 and stage > 1:
                state[f"{p}.downsample.0.weight"] = torch.randn(out_ch, in_ch, 1, 1)
                bn(f"{p}.downsample.1", out_ch)
        in_ch = out_ch
    state["fc.weight"] = torch.randn(1000, 512)
    state["fc.bias"] = torch.randn(1000)
    return state


def test_default_parameter_count_is_the_papers():
    n = count_parameters(KaliCalibNet(NetConfig()))
    assert 14.0e6 <= n <= 15.0e6, n


@pytest.mark.parametrize("size", [(64, 64), (96, 48), (100, 60)])  # (W, H); 100x60: odd strides
def test_output_is_logits_at_quarter_resolution(size):
    w, h = size
    model = KaliCalibNet(TINY).eval()
    with torch.no_grad():
        y = model(torch.randn(2, 3, h, w))
    assert y.shape == (2, 6, h // 4, w // 4)
    assert not torch.allclose(y.softmax(1).sum(1), y.sum(1))  # raw logits, not probabilities


@pytest.mark.parametrize("stride,position,pool", [(8, "end", 1), (16, "middle", 2)])
def test_alternative_layouts_keep_the_output_shape(stride, position, pool):
    cfg = NetConfig(n_channels=5, width=8, output_stride=stride, nonlocal_position=position,
                    nonlocal_key_pool=pool)
    model = KaliCalibNet(cfg).eval()
    assert model.encoder.stage_strides[-1] == stride
    with torch.no_grad():
        assert model(torch.randn(1, 3, 64, 96)).shape == (1, 5, 16, 24)


def test_last_two_stages_are_dilated_and_carry_nonlocal_blocks():
    model = KaliCalibNet(NetConfig())
    for stage in (model.encoder.layer3, model.encoder.layer4):
        assert all(block.conv2.dilation == (2, 2) for block in stage)
    assert model.encoder.layer2[0].conv2.dilation == (1, 1)
    assert isinstance(model.nonlocal3, NonLocalBlock) and isinstance(model.nonlocal4, NonLocalBlock)
    assert KaliCalibNet(NetConfig(nonlocal_stages=())).nonlocal3 is None


def test_nonlocal_block_is_identity_at_init_and_not_after_training_its_bn():
    block = NonLocalBlock(16, key_pool=2).eval()
    x = torch.randn(2, 16, 5, 7)
    assert torch.equal(block(x), x)
    torch.nn.init.ones_(block.bn.weight)
    assert not torch.allclose(block(x), x)


def test_torchvision_checkpoint_loads_key_for_key(tmp_path):
    state = torchvision_resnet18_state_dict()
    path = tmp_path / "resnet18.pth"
    torch.save(state, path)
    model = KaliCalibNet(NetConfig())
    loaded, missing = load_pretrained_encoder(model, path)
    assert missing == []
    assert len(loaded) == len(state) - 2  # everything but fc.weight / fc.bias
    assert torch.equal(model.encoder.layer4[1].conv2.weight, state["layer4.1.conv2.weight"])
    assert torch.equal(model.encoder.layer3[0].downsample[1].running_var,
                       state["layer3.0.downsample.1.running_var"])


def test_build_model_reports_missing_keys_of_a_partial_checkpoint(tmp_path):
    state = {f"module.{k}": v for k, v in torchvision_resnet18_state_dict().items()
             if not k.startswith("layer4")}
    path = tmp_path / "partial.pth"
    torch.save(state, path)
    _, report = build_model(NetConfig(pretrained=str(path)))
    assert report["missing"] and all(k.startswith("layer4.") for k in report["missing"])
    assert "conv1.weight" in report["loaded"]


def test_bad_pretrained_inputs_raise_one_line_errors(tmp_path, monkeypatch):
    with pytest.raises(InputError, match="not found"):
        load_pretrained_encoder(KaliCalibNet(TINY), tmp_path / "nope.pth")
    junk = tmp_path / "junk.pth"
    junk.write_bytes(b"not a checkpoint")
    with pytest.raises(InputError, match="junk.pth"):
        load_pretrained_encoder(KaliCalibNet(TINY), junk)
    with pytest.raises(InputError, match="no ResNet-18 encoder key"):
        load_pretrained_encoder(KaliCalibNet(TINY), {"foo": torch.zeros(1)})

    def offline(*args, **kwargs):
        raise OSError("network is unreachable")

    monkeypatch.setattr(torch.hub, "load_state_dict_from_url", offline)
    with pytest.raises(InputError, match="offline, pass --pretrained PATH"):
        load_pretrained_encoder(KaliCalibNet(TINY), "imagenet")


def test_gradients_flow_through_the_skips(monkeypatch):
    torch.manual_seed(0)
    model = KaliCalibNet(TINY)
    captured = {}

    def keep(module, inputs, output):
        output.retain_grad()
        captured["f1"] = output

    model.encoder.layer1.register_forward_hook(keep)
    x = torch.randn(2, 3, 64, 64)
    model(x).square().sum().backward()
    with_skip = captured["f1"].grad.clone()
    model.zero_grad()
    original = KaliCalibNet._up
    monkeypatch.setattr(KaliCalibNet, "_up",
                        lambda self, d, y, skip: original(self, d, y, skip.detach()))
    model(x).square().sum().backward()
    assert not torch.allclose(with_skip, captured["f1"].grad)


def test_release_round_trip_and_trace_at_a_new_size(tmp_path):
    torch.manual_seed(1)
    model = KaliCalibNet(TINY).eval()
    meta = {"net": TINY.as_dict(), "grid": {"sampling": "uniform", "with_rims": False},
            "input_size": [64, 48]}
    path = tmp_path / "release.pt"
    save_release(model, meta, path)
    loaded, got_meta = load_checkpoint(path)
    assert got_meta == meta and not loaded.training
    x = torch.randn(1, 3, 48, 64)
    with torch.no_grad():
        assert torch.allclose(loaded(x), model(x), atol=2e-2)
        with warnings.catch_warnings():  # jit.trace is deprecated but shows size-generic ops
            warnings.simplefilter("ignore", DeprecationWarning)
            traced = torch.jit.trace(model, x)
        x2 = torch.randn(1, 3, 60, 100)
        assert torch.allclose(traced(x2), model(x2), atol=1e-5)


def test_load_checkpoint_rejects_foreign_files(tmp_path):
    path = tmp_path / "other.pt"
    torch.save({"weights": torch.zeros(2)}, path)
    with pytest.raises(InputError, match="not a kalicalib checkpoint"):
        load_checkpoint(path)
    with pytest.raises(InputError, match="net config: width"):
        NetConfig(width=3)
    with pytest.raises(InputError, match="unknown keys"):
        NetConfig.from_dict({"widht": 8})
