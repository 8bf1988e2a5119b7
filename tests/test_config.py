"""Config system: typed dataclasses, files, overrides, one-line errors that name the key."""

from dataclasses import dataclass
from typing import Literal

import pytest

from mocap.config import field_docs, from_dict, load_config, param, save_config, to_dict
from mocap.errors import ConfigError


@dataclass
class Inner:
    lam: float = param(0.3, "weight of the view-view term", source="paper")
    mode: Literal["grid", "none"] = param("grid", "background model")


@dataclass
class Outer:
    particles: int = param(40, "extra particles P", source="paper")
    stages: list[str] = param(["torso", "arm"], "stage order")
    inner: Inner = param(Inner(), "nested")
    seed: int | None = param(None, "seed")


def test_defaults_and_roundtrip(tmp_path):
    cfg = from_dict(Outer, {})
    assert cfg.particles == 40 and cfg.inner.lam == 0.3
    save_config(cfg, tmp_path / "c.yaml")
    again = load_config(Outer, tmp_path / "c.yaml")
    assert to_dict(again) == to_dict(cfg)


def test_file_and_overrides(tmp_path):
    (tmp_path / "c.yaml").write_text("particles: 10\ninner:\n  mode: none\n")
    (tmp_path / "c.toml").write_text("particles = 12\n[inner]\nlam = 1\n")
    cfg = load_config(Outer, tmp_path / "c.yaml", ["inner.lam=0.5", "seed=3"])
    assert (cfg.particles, cfg.inner.mode, cfg.inner.lam, cfg.seed) == (10, "none", 0.5, 3)
    cfg = load_config(Outer, tmp_path / "c.toml")
    assert cfg.particles == 12 and cfg.inner.lam == 1.0 and isinstance(cfg.inner.lam, float)


def test_exponent_floats_are_numbers(tmp_path):
    """YAML 1.1 reads ``1e-9`` as a string; our loader reads it as YAML 1.2 does, in files and --set."""
    (tmp_path / "c.yaml").write_text("inner:\n  lam: 5e-3\n")
    cfg = load_config(Outer, tmp_path / "c.yaml", [])
    assert cfg.inner.lam == 0.005
    cfg = load_config(Outer, None, ["inner.lam=1e-9"])
    assert cfg.inner.lam == 1e-9
    with pytest.raises(ConfigError, match="inner.mode"):  # a word stays a word
        load_config(Outer, None, ["inner.mode=1e"])


@pytest.mark.parametrize(
    "data, key",
    [
        ({"particle": 3}, "particle"),
        ({"inner": {"lamda": 3}}, "inner.lamda"),
        ({"particles": "many"}, "particles"),
        ({"particles": 1.5}, "particles"),
        ({"inner": {"mode": "grids"}}, "inner.mode"),
        ({"stages": "torso"}, "stages"),
        ({"inner": 3}, "inner"),
    ],
)
def test_errors_name_the_key(data, key):
    with pytest.raises(ConfigError) as e:
        from_dict(Outer, data)
    msg = str(e.value)
    assert f"'{key}'" in msg and "\n" not in msg


def test_bad_files(tmp_path):
    with pytest.raises(ConfigError, match="not found"):
        load_config(Outer, tmp_path / "nope.yaml")
    (tmp_path / "bad.yaml").write_text("a: [1,\n")
    with pytest.raises(ConfigError, match="cannot parse"):
        load_config(Outer, tmp_path / "bad.yaml")
    with pytest.raises(ConfigError, match="key.sub=value"):
        load_config(Outer, None, ["particles"])


def test_docs_and_sources():
    docs = field_docs(Outer)
    assert docs["particles"] == ("extra particles P", "paper")
    assert docs["inner.lam"][1] == "paper" and docs["seed"][1] == "chosen"


@dataclass
class Parent:
    inner: Inner = param(Inner(lam=0.7, mode="none"), "a nested default that differs from Inner()")


def test_partial_nested_override_keeps_the_parents_defaults():
    cfg = load_config(Parent, None, ["inner.lam=0.1"])
    assert cfg.inner.lam == 0.1 and cfg.inner.mode == "none"  # not Inner()'s "grid"
    with pytest.raises(ConfigError, match="'inner.lamda'"):
        load_config(Parent, None, ["inner.lamda=0.1"])
