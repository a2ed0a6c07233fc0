"""Typed configuration (layer L6): one section per subsystem, defaults in code, loaded from TOML with overrides.

Each subsystem owns its section model next to its code (``auvnav.<subsystem>.config``); this module only gathers
them into :class:`AuvnavConfig`, so that everything a run needs is in one object that can be saved with the run.

Overrides use dotted keys, ``"fusion.gate_probability=0.999"``, values parsed as TOML.
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from .errors import ConfigError
from .eval.config import EvalConfig, RunConfig
from .fusion.config import FusionConfig
from .sim.config import SimConfig
from .sonar.config import SonarConfig
from .types._toml import boolean_for_number, misspelt_key_hint
from .vision.config import VisionConfig

__all__ = ["AuvnavConfig", "GeneralConfig", "dump_defaults", "load_config"]


class GeneralConfig(BaseModel):
    """Settings that concern the whole run."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    seed: int = Field(0, ge=0, description="seed of every random generator in the run")


class AuvnavConfig(BaseModel):
    """The whole configuration: one section per subsystem."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    general: GeneralConfig = GeneralConfig()
    fusion: FusionConfig = FusionConfig()
    eval: EvalConfig = EvalConfig()
    run: RunConfig = Field(default_factory=RunConfig)  # its sensors default to the registry as it is then
    vision: VisionConfig = VisionConfig()
    sim: SimConfig = SimConfig()
    sonar: SonarConfig = SonarConfig()


def _format_validation(exc: ValidationError, source: str) -> str:
    err = exc.errors()[0]
    loc = ".".join(str(x) for x in err["loc"])
    msg = err["msg"]
    if err["type"] == "extra_forbidden":
        msg = "unknown key" + misspelt_key_hint(AuvnavConfig, tuple(err["loc"]))[1]
    more = f" (and {len(exc.errors()) - 1} more)" if len(exc.errors()) > 1 else ""
    return f"{source}: {loc}: {msg}{more}"


def _set_dotted(d: dict[str, Any], key: str, value: Any) -> None:
    parts = key.split(".")
    for p in parts[:-1]:
        d = d.setdefault(p, {})
        if not isinstance(d, dict):
            raise ConfigError(f"override {key!r}: {p!r} is not a section")
    d[parts[-1]] = value


def load_config(path: str | Path | None = None, overrides: list[str] | tuple[str, ...] = ()) -> AuvnavConfig:
    """Load a configuration file (TOML) and apply ``key=value`` overrides.

    Parameters
    ----------
    path : str or Path, optional
        TOML file; missing sections take their defaults.
    overrides : sequence of str
        ``"section.key=value"`` items, value in TOML syntax (strings may be bare).

    Returns
    -------
    AuvnavConfig

    Raises
    ------
    ConfigError
        Unreadable file, bad TOML, unknown key or out-of-range value (named by its dotted key).
    """
    data: dict[str, Any] = {}
    source = "config"
    if path is not None:
        source = str(path)
        try:
            if Path(path).exists() and not Path(path).is_file():  # a folder, a FIFO (would block), a device
                raise ConfigError(f"{path}: not a regular file; expected a configuration TOML file")
            data = tomllib.loads(Path(path).read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise ConfigError(f"{path}: config file not found") from None
        except (OSError, UnicodeDecodeError) as exc:
            raise ConfigError(f"{path}: cannot read config file ({exc})") from None
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(f"{path}: invalid TOML ({exc})") from None
        except RecursionError:
            raise ConfigError(f"{path}: invalid TOML (arrays or tables nested too deeply)") from None
    for item in overrides:
        if "=" not in item:
            raise ConfigError(f"override {item!r}: expected section.key=value")
        key, raw = item.split("=", 1)
        try:
            value = tomllib.loads(f"v = {raw}")["v"]
        except (tomllib.TOMLDecodeError, RecursionError):
            value = raw
        _set_dotted(data, key.strip(), value)
    found = boolean_for_number(data, AuvnavConfig)
    if found:  # pydantic would read it as 1: accel_scale_sigma_ppm = true would be a 1 ppm prior
        raise ConfigError(f"{source}: {found}")
    try:
        return AuvnavConfig.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(_format_validation(exc, source)) from None


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if v is None:
        return '""'
    return repr(v)


def _dump_model(model: BaseModel, prefix: str, out: list[str]) -> None:
    scalars, subs = [], []
    for name, info in type(model).model_fields.items():
        value = getattr(model, name)
        (subs if isinstance(value, BaseModel) else scalars).append((name, info, value))
    if scalars:
        out.append(f"[{prefix}]")
        doc = (type(model).__doc__ or "").strip().splitlines()
        if doc:
            out.insert(len(out) - 1, f"# {doc[0]}")
        for name, info, value in scalars:
            if value is None:
                out.append(f"# {name} =   # unset" + (f"; {info.description}" if info.description else ""))
                continue
            comment = f"  # {info.description}" if info.description else ""
            out.append(f"{name} = {_toml_value(value)}{comment}")
        out.append("")
    for name, _info, value in subs:
        _dump_model(value, f"{prefix}.{name}" if prefix else name, out)


def dump_defaults() -> str:
    """The default configuration as commented TOML (what ``auvnav config dump`` writes)."""
    out = ["# auvnav configuration: every key with its default. Edit and pass with --config FILE.", ""]
    _dump_model(AuvnavConfig(), "", out)
    return "\n".join(out).rstrip() + "\n"
