"""Run configuration: frozen dataclasses loadable from TOML, overridable from the command line,
and written in full beside every run's outputs."""

from __future__ import annotations

import dataclasses
import tomllib
from pathlib import Path
from typing import Any, TypeVar

from dse.util.io import atomic_write_json

__all__ = [
    "load_config",
    "to_jsonable",
    "write_config",
]

T = TypeVar("T")


def load_config(cls: type[T], path: Path | None = None, **overrides: Any) -> T:
    """Builds the dataclass ``cls`` from defaults, then the TOML file ``path`` (if given), then
    the non-None ``overrides``. Unknown keys raise ValueError naming the key and the file."""
    if not dataclasses.is_dataclass(cls):
        raise TypeError(f"load_config(): {cls!r} is not a dataclass")
    names = {f.name for f in dataclasses.fields(cls)}
    values: dict[str, Any] = {}
    if path is not None:
        try:
            with open(path, "rb") as fh:
                data = tomllib.load(fh)
        except FileNotFoundError:
            raise FileNotFoundError(f"config file {path} does not exist") from None
        except tomllib.TOMLDecodeError as err:
            raise ValueError(f"config file {path} is not valid TOML: {err}") from None
        except UnicodeDecodeError as err:
            raise ValueError(
                f"config file {path} is not valid TOML: not UTF-8 text (byte "
                f"0x{err.object[err.start]:02x} at offset {err.start})"
            ) from None
        for key, value in data.items():
            if key not in names:
                raise ValueError(
                    f"config file {path}: unknown key '{key}', expected one of {sorted(names)}"
                )
            values[key] = value
    for key, value in overrides.items():
        if value is None:
            continue
        if key not in names:
            raise ValueError(f"unknown option '{key}' for {cls.__name__}")
        values[key] = value
    field_types = {f.name: f.type for f in dataclasses.fields(cls)}
    for key, value in values.items():
        if field_types[key] in ("Path", Path) and isinstance(value, str):
            values[key] = Path(value)
    return cls(**values)


def to_jsonable(obj: Any) -> Any:
    """Dataclasses, paths and tuples as plain JSON values."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: to_jsonable(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, Path):
        return str(obj)
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    return obj


def write_config(config: Any, out_dir: Path, name: str = "config.json", **extra: Any) -> Path:
    """Writes the full resolved ``config`` (plus ``extra`` entries) to ``out_dir/name``."""
    out_dir.mkdir(parents=True, exist_ok=True)
    payload = {"config": to_jsonable(config), **{k: to_jsonable(v) for k, v in extra.items()}}
    return atomic_write_json(out_dir / name, payload)
