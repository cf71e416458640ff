"""Training the neural router: configs, a CPU smoke run, exact resume, export, and 2-process DDP."""

from __future__ import annotations

import hashlib
import json
import os
import socket
from dataclasses import replace
from pathlib import Path

import pytest
import torch
import torch.multiprocessing as mp

from models.neural.checkpoint import export_weights, load_checkpoint, load_weights, manifest_path, read_log
from models.neural.config import PolicyConfig, RouterTrainConfig, load_config
from models.neural.policy import RoutingPolicy
from models.neural.train import train_router

CONFIGS = Path(__file__).resolve().parents[1] / "configs"
SMOKE = CONFIGS / "router_smoke.json"


@pytest.mark.parametrize("name", ["router.json", "router_smoke.json"])
def test_config_files_map_one_to_one_onto_the_dataclass(name):
    """Each shipped config loads, keeps the paper's architecture (128 / 3 layers / 8 heads) and round-trips."""
    raw = json.loads((CONFIGS / name).read_text())
    config = load_config(CONFIGS / name)
    assert config.to_dict() == json.loads(json.dumps(raw))
    assert (config.policy.d_model, config.policy.num_layers, config.policy.num_heads) == (128, 3, 8)
    assert config.num_augmentations == 8 and config.lr == 1e-4 and config.max_grad_norm == 1.0


@pytest.mark.parametrize(
    ("defect", "change", "message"),
    [
        ("UnknownKey", lambda raw: raw | {"batchsize": 3}, "config has unknown key\\(s\\): batchsize"),
        ("MissingData", lambda raw: {k: v for k, v in raw.items() if k != "data"}, "must hold a 'data' object"),
        ("LearningRateZero", lambda raw: raw | {"lr": 0}, "lr and max_grad_norm must be positive"),
        ("HeadsNotDividing", lambda raw: raw | {"policy": raw["policy"] | {"num_heads": 7}}, "multiple of num_heads"),
        ("TooManyAugmentations", lambda raw: raw | {"num_augmentations": 9}, "num_augmentations must lie in 1..8"),
        ("DeviceUnknown", lambda raw: raw | {"device": "tpu"}, "device must be one of auto, cpu, cuda"),
    ],
)
def test_invalid_configs_are_rejected_by_name(defect, change, message):
    """A config file with a defect raises ValueError saying what is wrong."""
    raw = json.loads(SMOKE.read_text())
    with pytest.raises(ValueError, match=message):
        RouterTrainConfig.from_dict(change(raw))


def _parameters(policy) -> dict[str, torch.Tensor]:
    return {k: v.detach().clone() for k, v in policy.state_dict().items()}


def test_smoke_training_checkpoints_and_resumes_exactly(tmp_path):
    """2 steps then a resume to 3 write checkpoints and log rows 1..3, and end where 3 straight steps end."""
    config = load_config(SMOKE)  # 3 steps, validation every 2, a checkpoint every step
    first = train_router(replace(config, steps=2), tmp_path / "a", progress=False)
    assert first.step == 2 and (tmp_path / "a" / "latest.pt").is_file() and (tmp_path / "a" / "best.pt").is_file()
    assert load_checkpoint(tmp_path / "a" / "latest.pt").step == 2
    resumed = train_router(config, tmp_path / "a", progress=False)
    assert resumed.step == 3
    assert [row["step"] for row in read_log(tmp_path / "a")] == [1, 2, 3]
    assert [row["val_reward"] is not None for row in read_log(tmp_path / "a")] == [False, True, True]
    straight = train_router(config, tmp_path / "b", progress=False)
    assert read_log(tmp_path / "b")[-1]["train_reward"] == read_log(tmp_path / "a")[-1]["train_reward"]
    for name, value in _parameters(straight.policy).items():
        assert torch.equal(value, _parameters(resumed.policy)[name]), name
    # Changing the data (not only the step count) of a run cannot be resumed.
    with pytest.raises(ValueError, match="cannot resume: data"):
        train_router(replace(config, data=replace(config.data, alpha=0.5)), tmp_path / "a", progress=False)


def test_export_writes_weights_and_a_manifest_that_names_them(tmp_path):
    """Exported weights reload to the best checkpoint's parameters; the manifest holds their sha256 and curve."""
    config = load_config(SMOKE)
    train_router(config, tmp_path / "run", progress=False)
    manifest = json.loads(export_weights(tmp_path / "run", tmp_path / "w" / "router.pt").read_text())
    weights = tmp_path / "w" / "router.pt"
    assert manifest_path(weights).is_file()
    assert manifest["sha256"] == hashlib.sha256(weights.read_bytes()).hexdigest()
    assert [point["step"] for point in manifest["validation_curve"]] == [2, 3]
    assert manifest["seed"] == 0 and manifest["config"] == config.to_dict() and manifest["hardware"]["world_size"] == 1
    best = load_checkpoint(tmp_path / "run" / "best.pt")
    assert manifest["steps"] == best.step
    for name, value in load_weights(weights).state_dict().items():
        assert torch.equal(value, best.model[name]), name


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def _ddp_worker(rank: int, world: int, port: int, out_dir: str) -> None:
    """One torchrun-like process: the environment torchrun would set, then 2 training steps."""
    os.environ.update(
        MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port), WORLD_SIZE=str(world), RANK=str(rank), LOCAL_RANK=str(rank)
    )
    torch.set_num_threads(1)
    config = replace(load_config(SMOKE), steps=2, val_every=2, checkpoint_every=2)
    result = train_router(config, Path(out_dir) / "run", progress=False)
    torch.save(result.policy.state_dict(), Path(out_dir) / f"rank{rank}.pt")


def test_two_process_distributed_training_keeps_ranks_identical(tmp_path):
    """Two gloo processes of DistributedDataParallel end 2 steps with identical parameters, changed from the start."""
    mp.spawn(_ddp_worker, args=(2, _free_port(), str(tmp_path)), nprocs=2, join=True)
    rank0 = torch.load(tmp_path / "rank0.pt", weights_only=True)
    rank1 = torch.load(tmp_path / "rank1.pt", weights_only=True)
    torch.manual_seed(0)
    initial = RoutingPolicy(PolicyConfig()).state_dict()
    assert all(torch.equal(rank0[name], rank1[name]) for name in rank0)
    assert not all(torch.equal(rank0[name], initial[name]) for name in rank0)
    assert [row["step"] for row in read_log(tmp_path / "run")] == [2]
    assert load_checkpoint(tmp_path / "run" / "latest.pt").hardware["world_size"] == 2
