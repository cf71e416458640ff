"""Shared named instances for the spec tests."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

from models.problem import Instance

#: The service fixtures (SQLite and PostgreSQL apps) live in their own module.
pytest_plugins = ["conftest_service"]

#: The Chao TOP benchmark set, part of the repository (benchmarks/top_chao).
CHAO_DIR = Path(__file__).resolve().parents[1] / "benchmarks" / "top_chao"


@pytest.fixture
def line3() -> Instance:
    """Depot (0, 0); targets T0 (1, 0) p=2 q=0.5, T1 (2, 0) p=3 q=0.5, T2 (0, 1) p=1 q=1.0.

    UAV 0: capacity 1, range 4. UAV 1: capacity 2, range 2.5. alpha 0.01, beta 0.1.
    """
    return Instance(
        depot=[0.0, 0.0],
        xy=[[1.0, 0.0], [2.0, 0.0], [0.0, 1.0]],
        prize=[2.0, 3.0, 1.0],
        demand=[0.5, 0.5, 1.0],
        capacity=[1.0, 2.0],
        range=[4.0, 2.5],
        alpha=0.01,
        beta=0.1,
        name="line3",
    )


@pytest.fixture
def chao_dir() -> Path:
    """The Chao TOP benchmark folder of the repository."""
    assert CHAO_DIR.is_dir(), f"{CHAO_DIR} is part of the repository"
    return CHAO_DIR


@pytest.fixture(autouse=True)
def _one_torch_thread():
    """Neural tests run on one torch thread: small tensors run fastest so, above all on a busy machine.

    Torch is never imported here: the fixture acts only once a test module has loaded it.
    """
    torch = sys.modules.get("torch")
    if torch is None:
        yield
        return
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)
