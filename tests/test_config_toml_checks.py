"""The run configuration refuses what pydantic's lax mode would read silently, and names a misspelt key's fix."""

from __future__ import annotations

from pathlib import Path

import pytest

from auvnav.config import load_config
from auvnav.errors import ConfigError


def test_a_boolean_where_a_number_is_wanted_is_refused_naming_its_key(tmp_path: Path) -> None:
    cfg = tmp_path / "c.toml"
    cfg.write_text("[fusion.graph]\naccel_scale_sigma_ppm = true\n")
    with pytest.raises(ConfigError) as e:
        load_config(cfg)  # pydantic alone makes it a 1 ppm prior
    assert str(e.value) == f"{cfg}: fusion.graph.accel_scale_sigma_ppm: expected a number, got true (a TOML boolean)"
    with pytest.raises(ConfigError, match=r"fusion\.gate_probability: expected a number, got false"):
        load_config(None, ["fusion.gate_probability=false"])
    # a boolean where a boolean is wanted, and a number where a number is wanted, still load
    assert load_config(None, ["fusion.graph.accel_scale_sigma_ppm=300"]).fusion.graph.accel_scale_sigma_ppm == 300


def test_an_unknown_key_names_the_key_it_likely_misspells() -> None:
    with pytest.raises(ConfigError, match=r"fusion\.bakend: unknown key; did you mean 'backend'\?"):
        load_config(None, ["fusion.bakend=graph"])
    with pytest.raises(ConfigError) as e:
        load_config(None, ["fusion.zzzz=1"])
    assert str(e.value).endswith("fusion.zzzz: unknown key")
