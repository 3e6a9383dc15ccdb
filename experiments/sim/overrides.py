"""Overrides of a scenario's fields by dotted path: ``--set KEY=VALUE`` and the sweeps' grids.

A path names a field of the scenario file: ``"control.avoid_collisions"``,
``"camera.feature_noise_px"``, ``"failures.0.length_steps"`` (integers index
arrays of tables). A value is read as a TOML value (``true``, ``0.5``,
``[1.0, 2.0]``, ``"image"``); a bare word that is not one is taken as a string
(``measurement=image``). The changed scenario goes through the same checks as
a file, so a wrong type or an unknown field is named as in the TOML.
"""

from __future__ import annotations

import copy
import tomllib
from typing import Any

from experiments.sim import scenario as scenarios


def set_path(doc: dict, path: str, value, error: type[ValueError] = scenarios.ScenarioError) -> None:
    """Set ``doc[a][b][...] = value`` for ``path = "a.b..."`` (integers index arrays of tables)."""
    parts = path.split(".")
    if not all(parts):
        raise error(f"override {path!r}: an empty name in the dotted path")
    node = doc
    for i, part in enumerate(parts[:-1]):
        if isinstance(node, list):
            if not part.isdigit() or int(part) >= len(node):
                raise error(f"override {path!r}: {'.'.join(parts[:i + 1])} is not an index of that array")
            node = node[int(part)]
        else:
            if part not in node and parts[i + 1].isdigit():  # an index into an array the file does not have
                where = ".".join(parts[: i + 1])
                raise error(f"override {path!r}: the scenario has no {where} to index; give the whole array, "
                            f"as in --set '{where}=[{{...}}]'")
            node = node.setdefault(part, {})
        if not isinstance(node, (dict, list)):
            raise error(f"override {path!r}: {'.'.join(parts[:i + 1])} is not a table")
    last = parts[-1]
    if isinstance(node, list):
        if not last.isdigit() or int(last) >= len(node):
            raise error(f"override {path!r}: {last!r} is not an index of that array")
        node[int(last)] = value
    else:
        node[last] = value


def parse(text: str) -> tuple[str, Any]:
    """``"KEY=VALUE"`` as ``(key, value)``, the value read as TOML (a bare word as a string)."""
    key, sep, raw = text.partition("=")
    key, raw = key.strip(), raw.strip()
    if not sep or not key or not raw:
        raise scenarios.ScenarioError(f"--set {text!r}: expected KEY=VALUE, e.g. control.avoid_collisions=false")
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        if not raw.replace("-", "").replace("_", "").isalnum():
            raise scenarios.ScenarioError(f"--set {key}: {raw!r} is not a TOML value (quote a string)") from None
        value = raw
    return key, value


def apply(source: dict, items: list[str] | None) -> scenarios.Scenario:
    """The scenario ``source`` (a scenario file's table) with each ``KEY=VALUE`` of ``items`` set, checked."""
    doc = copy.deepcopy(source)
    for text in items or ():
        key, value = parse(text)
        set_path(doc, key, value)
    try:
        return scenarios.from_dict(doc)
    except scenarios.ScenarioError as exc:
        if not items:
            raise
        raise scenarios.ScenarioError(f"with --set {', '.join(items)}: {exc}") from None
