"""Typed configs for every stage: dataclasses loaded from YAML/TOML with dotted overrides.

Each stage declares a dataclass whose fields are made with :func:`param`, giving a default, a
one-line doc and where the number comes from (``"paper"`` for numbers Wang et al. give,
``"chosen"`` for numbers the paper leaves open). :func:`from_dict` builds a config from plain
data and refuses, in one line naming the key, any unknown key or value of the wrong type, so a
typo in an experiment file cannot silently fall back to a default.

Example::

    cfg = load_config(TrackConfig, "experiments/configs/paper.yaml", ["energy.lambda_vv=0.5"])
    save_config(cfg, out / "config.yaml")
"""

from __future__ import annotations

import dataclasses
import json
import types
import typing
from pathlib import Path
from typing import Any, Literal, TypeVar, Union, get_args, get_origin, get_type_hints

import yaml

from mocap.errors import ConfigError


class YamlLoader(yaml.SafeLoader):
    """PyYAML's safe loader with YAML 1.2 floats: ``1e-9`` is a number (YAML 1.1 wants ``1.0e-9``)."""


YamlLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    __import__("re").compile(r"^[-+]?(?:[0-9][0-9_]*\.?[0-9_]*|\.[0-9_]+)[eE][-+]?[0-9]+$"),
    list("-+0123456789."),
)


def yaml_load(text: str) -> Any:
    """Parse YAML text with :class:`YamlLoader`."""
    return yaml.load(text, Loader=YamlLoader)  # noqa: S506 (a SafeLoader subclass)

T = TypeVar("T")

SOURCES = ("paper", "chosen")


def param(default: Any, doc: str, source: str = "chosen", **kwargs: Any) -> Any:
    """A config field with its documentation.

    Args:
        default: the default value; lists/dicts/dataclasses are copied per instance.
        doc: one line saying what the field does.
        source: ``"paper"`` if the number is the paper's, ``"chosen"`` if it is ours.
    """
    if source not in SOURCES:
        raise ValueError(f"source must be one of {SOURCES}, got {source!r}")
    metadata = {"doc": doc, "source": source}
    if isinstance(default, (list, dict, set)) or dataclasses.is_dataclass(default):
        value = default
        return dataclasses.field(
            default_factory=lambda: _copy(value), metadata=metadata, **kwargs
        )
    return dataclasses.field(default=default, metadata=metadata, **kwargs)


def _copy(value: Any) -> Any:
    import copy

    return copy.deepcopy(value)


def field_docs(cls: type) -> dict[str, tuple[str, str]]:
    """Map of field name -> (doc, source) for a config dataclass (nested ones are dotted)."""
    out: dict[str, tuple[str, str]] = {}
    hints = get_type_hints(cls)
    for f in dataclasses.fields(cls):
        out[f.name] = (f.metadata.get("doc", ""), f.metadata.get("source", "chosen"))
        sub = hints[f.name]
        if dataclasses.is_dataclass(sub):
            for k, v in field_docs(sub).items():
                out[f"{f.name}.{k}"] = v
    return out


# ----------------------------------------------------------------------------- conversion


def _type_name(tp: Any) -> str:
    if tp is type(None):
        return "null"
    if isinstance(tp, type):
        return tp.__name__
    return str(tp).replace("typing.", "")


def _convert(value: Any, tp: Any, where: str) -> Any:
    """Check ``value`` against the annotation ``tp`` and convert it (lists to tuples etc.)."""
    origin = get_origin(tp)
    if tp is Any:
        return value
    if origin in (Union, types.UnionType):
        errors = []
        for arm in get_args(tp):
            try:
                return _convert(value, arm, where)
            except ConfigError as e:
                errors.append(str(e))
        raise ConfigError(f"config key '{where}': {value!r} is not a {_type_name(tp)}")
    if origin is Literal:
        choices = get_args(tp)
        if value not in choices:
            raise ConfigError(
                f"config key '{where}': {value!r} is not one of {', '.join(map(repr, choices))}"
            )
        return value
    if tp is type(None):
        if value is not None:
            raise ConfigError(f"config key '{where}': expected null, got {value!r}")
        return None
    if dataclasses.is_dataclass(tp):
        if dataclasses.is_dataclass(value) and isinstance(value, tp):
            return value
        if not isinstance(value, dict):
            raise ConfigError(
                f"config key '{where}': expected a mapping for {tp.__name__}, got {value!r}"
            )
        return from_dict(tp, value, prefix=where + ".")
    if origin in (list, tuple):
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"config key '{where}': expected a list, got {value!r}")
        args = get_args(tp)
        if origin is tuple and args and args[-1] is not Ellipsis:
            if len(args) != len(value):
                raise ConfigError(
                    f"config key '{where}': expected {len(args)} items, got {len(value)}"
                )
            return tuple(_convert(v, a, f"{where}[{i}]") for i, (v, a) in enumerate(zip(value, args)))
        item = args[0] if args else Any
        items = [_convert(v, item, f"{where}[{i}]") for i, v in enumerate(value)]
        return tuple(items) if origin is tuple else items
    if origin is dict:
        if not isinstance(value, dict):
            raise ConfigError(f"config key '{where}': expected a mapping, got {value!r}")
        kt, vt = get_args(tp) or (Any, Any)
        return {_convert(k, kt, where): _convert(v, vt, f"{where}.{k}") for k, v in value.items()}
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"config key '{where}': expected true/false, got {value!r}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"config key '{where}': expected an integer, got {value!r}")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"config key '{where}': expected a number, got {value!r}")
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"config key '{where}': expected a string, got {value!r}")
        return value
    if isinstance(tp, type):
        if not isinstance(value, tp):
            raise ConfigError(f"config key '{where}': expected {tp.__name__}, got {value!r}")
        return value
    return value


def from_dict(cls: type[T], data: dict[str, Any] | None, prefix: str = "") -> T:
    """Build the dataclass ``cls`` from plain data; unknown keys and wrong types are errors.

    Missing keys take their defaults. Nested dataclass fields take nested mappings.
    """
    data = dict(data or {})
    hints = get_type_hints(cls)
    try:  # a partial nested mapping keeps the other fields of the field's own default
        data = _fill_defaults(cls, cls(), data, hints)
    except TypeError:  # a required field without default: nothing to fill from
        pass
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = [k for k in data if k not in names]
    if unknown:
        known = ", ".join(sorted(names))
        raise ConfigError(f"unknown config key '{prefix}{unknown[0]}' (known here: {known})")
    kwargs = {k: _convert(v, hints[k], prefix + k) for k, v in data.items()}
    try:
        obj = cls(**kwargs)
    except TypeError as e:  # a required field without default
        raise ConfigError(f"config '{prefix or cls.__name__}': {e}") from None
    for hook in ("validate", "check"):  # stage configs may check their own invariants
        fn = getattr(obj, hook, None)
        if callable(fn):
            fn()
    return obj


def _fill_defaults(cls: type, default: Any, data: dict[str, Any], hints: dict[str, Any]) -> dict[str, Any]:
    """Expand partial mappings of nested dataclass fields over the parent's default values.

    ``{"isa": {"iterations": 15}}`` must keep the other ISA settings of *this* parent's default
    (which may differ from the ISA class's own defaults), not reset them. Unknown keys pass
    through untouched so that :func:`from_dict` reports them.
    """
    out = dict(data)
    for f in dataclasses.fields(cls):
        if f.name not in data:
            continue
        value = data[f.name]
        sub = hints[f.name]
        base = getattr(default, f.name)
        if dataclasses.is_dataclass(sub) and isinstance(value, dict) and dataclasses.is_dataclass(base):
            sub_hints = get_type_hints(sub)
            filled = {k: to_dict(getattr(base, k)) for k in (g.name for g in dataclasses.fields(sub))}
            filled.update(_fill_defaults(sub, base, value, sub_hints))
            out[f.name] = filled
    return out


def to_dict(cfg: Any) -> Any:
    """Plain-data form of a config (tuples become lists), the inverse of :func:`from_dict`."""
    if dataclasses.is_dataclass(cfg):
        return {f.name: to_dict(getattr(cfg, f.name)) for f in dataclasses.fields(cfg)}
    if isinstance(cfg, (list, tuple)):
        return [to_dict(v) for v in cfg]
    if isinstance(cfg, dict):
        return {k: to_dict(v) for k, v in cfg.items()}
    return cfg


# ----------------------------------------------------------------------------- files


def read_config_file(path: str | Path) -> dict[str, Any]:
    """Read a YAML (``.yaml``/``.yml``), TOML (``.toml``) or JSON file into a mapping."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"config file not found: {path}")
    text = path.read_text()
    try:
        if path.suffix == ".toml":
            import tomllib

            data = tomllib.loads(text)
        elif path.suffix == ".json":
            data = json.loads(text)
        else:
            data = yaml_load(text)
    except Exception as e:  # parser errors are multi-line: keep the first line
        first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise ConfigError(f"cannot parse config file {path}: {first}") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"config file {path} must hold a mapping at the top level")
    return data


def parse_override(text: str) -> tuple[list[str], Any]:
    """``"energy.lambda_vv=0.3"`` -> (["energy", "lambda_vv"], 0.3); values parsed as YAML."""
    if "=" not in text:
        raise ConfigError(f"override '{text}' must look like key.sub=value")
    key, raw = text.split("=", 1)
    key = key.strip()
    if not key:
        raise ConfigError(f"override '{text}' has no key")
    try:
        value = yaml_load(raw) if raw.strip() else ""
    except yaml.YAMLError:
        value = raw
    return key.split("."), value


def apply_overrides(data: dict[str, Any], overrides: typing.Iterable[str]) -> dict[str, Any]:
    """Return a copy of ``data`` with dotted ``key=value`` overrides set (nested maps created)."""
    data = _copy(data)
    for text in overrides:
        keys, value = parse_override(text)
        node = data
        for k in keys[:-1]:
            child = node.get(k)
            if child is None:
                child = node[k] = {}
            if not isinstance(child, dict):
                raise ConfigError(f"override '{text}': '{k}' is not a section")
            node = child
        node[keys[-1]] = value
    return data


def merge(base: dict[str, Any], update: dict[str, Any]) -> dict[str, Any]:
    """Deep merge of two plain mappings (``update`` wins)."""
    out = _copy(base)
    for k, v in update.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = merge(out[k], v)
        else:
            out[k] = _copy(v)
    return out


def load_config(
    cls: type[T],
    path: str | Path | None = None,
    overrides: typing.Iterable[str] = (),
    base: dict[str, Any] | None = None,
) -> T:
    """Load ``cls`` from an optional file, merged over ``base``, then dotted overrides."""
    data = _copy(base or {})
    if path is not None:
        data = merge(data, read_config_file(path))
    data = apply_overrides(data, overrides)
    return from_dict(cls, data)


def save_config(cfg: Any, path: str | Path) -> None:
    """Write the fully resolved config as YAML (what ``load_config`` reads back)."""
    Path(path).write_text(yaml.safe_dump(to_dict(cfg), sort_keys=False))


def commented_yaml(cfg: Any, header: str = "") -> str:
    """YAML of a config with each field's doc and source (paper / chosen) as a comment."""
    docs = field_docs(type(cfg))
    lines = [f"# {h}" for h in header.splitlines()] if header else []

    def emit(obj: Any, prefix: str, indent: int) -> None:
        try:  # the class's own defaults: a "paper" number changed here is no longer the paper's
            plain = type(obj)()
        except TypeError:
            plain = None
        for f in dataclasses.fields(obj):
            value = getattr(obj, f.name)
            key = prefix + f.name
            doc, source = docs.get(key, ("", "chosen"))
            if source == "paper" and plain is not None and not dataclasses.is_dataclass(value):
                base = getattr(plain, f.name)
                if to_dict(base) != to_dict(value):
                    source = f"chosen here; paper: {to_dict(base)}"
            pad = "  " * indent
            if dataclasses.is_dataclass(value):
                lines.append(f"{pad}{f.name}:  # {doc}")
                emit(value, key + ".", indent + 1)
                continue
            text = yaml.safe_dump({f.name: to_dict(value)}, default_flow_style=True, width=10_000).strip()
            if text.startswith("{") and text.endswith("}"):
                text = text[1:-1]
            lines.append(f"{pad}{text}  # [{source}] {doc}")

    emit(cfg, "", 0)
    return "\n".join(lines) + "\n"
