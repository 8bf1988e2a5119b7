"""Shared fixtures: the body model is built once per test session (anny's first build of its
cmu_mb rig takes about a minute; later ones load from its cache)."""

from pathlib import Path

import pytest
import torch

SHARED_DATA = Path(__file__).resolve().parents[2] / "shared" / "data"


@pytest.fixture(scope="session")
def body():
    from mocap.body import BodyModel

    return BodyModel.create()


@pytest.fixture(scope="session")
def body64():
    from mocap.body import BodyModel

    return BodyModel.create(dtype=torch.float64)


@pytest.fixture(scope="session")
def shared_data() -> Path:
    if not SHARED_DATA.is_dir():
        pytest.skip("../shared/data is not present")
    return SHARED_DATA
