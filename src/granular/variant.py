"""Scene variants: one scene with some of its values changed, written as TOML and read back.

Every place that makes a variant of a scene (`gemlab paper`'s seeds, frictions and
releases, `gemlab sweep`'s runs, `gemlab compare`'s cases, the benchmarks and the tests)
goes through `scene_variant`: the scene text is read as data (tomllib), each dotted key is
set (numbers index lists, so `stages.1.cyclic.cycles`; a negative number counts from the
end), the data are written with tomli-w, and the text is parsed back as a scene, so that a
bad value fails here with the scene's own message. Comments of the base scene are not kept;
`header` (comment lines) says what the variant is.

    >>> from granular.variant import scene_variant
    >>> text = scene_variant(base_text, {"specimen.seed": 3,
    ...                                  "materials.preparation_friction_deg": 20.0})
"""
from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping
from pathlib import Path

import tomli_w

from granular.errors import InputError

REMOVE = None  # a value of None removes the key (TOML has no null)


def _index(node: list, key: str, path: str, src: str) -> int:
    try:
        k = int(key)
    except ValueError:
        raise InputError(f"{src}: {path}: {key!r} is not a list index") from None
    if not -len(node) <= k < len(node):
        raise InputError(f"{src}: {path}: no entry {k} (the list has {len(node)})")
    return k % len(node)


def walk(data: dict, path: str, *, src: str = "<scene>", what: str = "the scene",
         create: bool = False):
    """(container, key) that the dotted `path` names in `data`; with `create`, missing
    tables on the way are made (a missing table is otherwise an error naming it)."""
    keys = path.split(".")
    if not all(keys):
        raise InputError(f"{src}: {path!r}: not a dotted key")
    node = data
    for n, key in enumerate(keys[:-1]):
        where = ".".join(keys[:n + 1])
        if isinstance(node, list):
            node = node[_index(node, key, path, src)]
        elif isinstance(node, dict):
            if key not in node:
                if not create:
                    raise InputError(f"{src}: {path}: {what} has no {where}")
                node[key] = {}
            node = node[key]
        else:
            raise InputError(f"{src}: {path}: {where} is a value, not a table")
    if isinstance(node, list):
        return node, _index(node, keys[-1], path, src)
    if not isinstance(node, dict):
        raise InputError(f"{src}: {path}: {'.'.join(keys[:-1])} is a value, not a table")
    return node, keys[-1]


def set_values(data: dict, changes: Mapping[str, object], **kw) -> dict:
    """Set each dotted key of `changes` in `data` (in place; None removes the key)."""
    for path, value in changes.items():
        node, key = walk(data, path, **kw)
        if value is REMOVE:
            if isinstance(node, dict):
                node.pop(key, None)
            else:
                del node[key]
        else:
            node[key] = value
    return data


def _checked(value, path=""):
    """The value as tomli-w writes it: finite floats only (a scene has no inf or nan)."""
    if isinstance(value, float) and not math.isfinite(value):
        raise InputError(f"{path or 'a value'}: {value!r} cannot be written in a scene")
    if isinstance(value, dict):
        return {k: _checked(v, f"{path}.{k}" if path else k) for k, v in value.items()}
    if isinstance(value, list):
        return [_checked(v, f"{path}.{i}") for i, v in enumerate(value)]
    return value


def write_scene(data: dict, header: str = "") -> str:
    """TOML text of scene data (tomli-w), after the comment lines of `header`."""
    head = "".join(f"# {line}\n" for line in header.splitlines())
    return head + tomli_w.dumps(_checked(data))


def scene_variant(text: str, changes: Mapping[str, object], *, header: str = "",
                  src: str = "<scene>", base: Path | None = None, what: str = "the scene",
                  create: bool = True) -> str:
    """The scene `text` with the dotted keys of `changes` set (None removes one), written
    with tomli-w and parsed back as a scene (granular.scene.parse_scene, relative paths
    from `base`), so that a bad value fails here."""
    from granular.scene import parse_scene
    try:
        data = tomllib.loads(text.lstrip("\ufeff"))
    except tomllib.TOMLDecodeError as e:
        raise InputError(f"{src}: not TOML: {e}") from None
    set_values(data, changes, src=src, what=what, create=create)
    out = write_scene(data, header)
    parse_scene(out, src=src, base=base)
    return out
