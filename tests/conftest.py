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


@pytest.fixture(scope="session")
def tiny_take(tmp_path_factory):
    """A tiny synthetic 2-camera handheld take (built-in walk, 6 frames, 320x180)."""
    from mocap.synth.take import SynthConfig, synthesize

    out = tmp_path_factory.mktemp("takes") / "tiny"
    synthesize(SynthConfig(motion="builtin", cameras=2, frames=6, seed=3, width=320, height=180,
                           max_offset=4, name="tiny"), out, progress=False)
    return out
