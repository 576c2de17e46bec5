"""The diagnostics' names and units (proto/diagnostics.json): what result.h5 /series holds."""
from __future__ import annotations

import functools
import json
import pathlib
from dataclasses import dataclass

PATH = pathlib.Path(__file__).resolve().parents[2] / "diagnostics.json"


@dataclass(frozen=True)
class Series:
    name: str
    unit: str
    description: str


@functools.lru_cache(maxsize=1)
def series() -> dict[str, Series]:
    """name -> Series, in the engine's order."""
    doc = json.loads(PATH.read_text())
    return {s["name"]: Series(s["name"], s["unit"], s["description"]) for s in doc["series"]}


def unit(name: str) -> str:
    s = series().get(name)
    return s.unit if s else "?"
