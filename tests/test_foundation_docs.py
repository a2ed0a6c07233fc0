"""docs/mission-format.md is checked against the code: every mission.toml key, every column, every sonar array."""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

import pytest
from pydantic import BaseModel

from auvnav.io import SCHEMAS
from auvnav.io.bundle import SONAR_ARRAYS
from auvnav.types import mission as m

DOC = (Path(__file__).resolve().parents[1] / "docs" / "mission-format.md").read_text(encoding="utf-8")


def _section(title: str) -> str:
    """The text under the heading whose title starts with ``title``, up to the next heading of any level."""
    match = re.search(r"^#{2,3} " + re.escape(title) + r".*?$(.*?)(?=^#{2,3} |\Z)", DOC, flags=re.M | re.S)
    assert match, f"docs/mission-format.md has no heading {title!r}"
    return match.group(1)


def _keys(text: str) -> set[str]:
    return set(re.findall(r"^\| `([A-Za-z0-9_]+)`", text, flags=re.M))


SECTIONS: list[tuple[str, type[BaseModel]]] = [
    ("`top level`", m.MissionMeta),
    ("`[mission]`", m.MissionInfo),
    ("`[imu]`", m.ImuSpec),
    ("`[dvl]`", m.DvlSpec),
    ("`[depth]`", m.DepthSpec),
    ("`[heading]`", m.HeadingSpec),
    ("`[attitude]`", m.AttitudeSpec),
    ("`[altimeter]`", m.AltimeterSpec),
    ("`[position]`", m.PositionSpec),
    ("`[sonar]`", m.SonarSpec),
    ("`[camera]`", m.CameraSpec),
    ("`[truth] and [reference]`", m._Sensor),
    ("`[<sensor>.mount]`", m.Mount),
]


@pytest.mark.parametrize(("title", "model"), SECTIONS, ids=[s[0] for s in SECTIONS])
def test_every_mission_key_documented(title: str, model: type[BaseModel]) -> None:
    assert _keys(_section(title)) == set(model.model_fields), title
    for name, info in model.model_fields.items():
        assert info.description, f"{model.__name__}.{name} has no description"


def test_every_top_level_section_documented() -> None:
    documented = {t.strip("`[]") for t, _ in SECTIONS}
    for name in m.MissionMeta.model_fields:
        if name in ("format_version", "truth", "reference"):
            continue
        assert name in documented


@pytest.mark.parametrize("stream", sorted(SCHEMAS))
def test_every_column_documented(stream: str) -> None:
    text = _section("`truth.csv`" if stream == "reference" else f"`{stream}.csv`")
    cells = set(re.findall(r"`([a-z0-9_]+)`", "\n".join(ln for ln in text.splitlines() if ln.startswith("| `"))))
    assert {c.name for c in SCHEMAS[stream]} <= cells


def test_every_sonar_array_documented() -> None:
    assert set(SONAR_ARRAYS) == _keys(_section("`sonar.npz`"))


def test_example_toml_in_doc_is_valid() -> None:
    block = re.search(r"```toml\n(.*?)```", DOC, flags=re.S)
    assert block
    meta = m.MissionMeta.model_validate(tomllib.loads(block.group(1)))
    assert meta.dvl is not None and meta.dvl.mount.time_offset_s == 0.05
