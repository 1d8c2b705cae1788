"""Edit a cell file's values in place, keeping its comments, layout and relative paths.

A calibration changes a handful of numbers in a file an integrator wrote and commented; dumping
the parsed YAML again would drop every comment and reorder nothing useful. So the new values are
spliced into the text at the spans PyYAML's composer reports for them (a leaf value is replaced,
a mapping is descended into, a missing key is added at the end of its mapping), the result is
parsed again to check it says what was meant, and the file is replaced atomically: written to a
temporary file in the same folder, flushed to disk, then ``os.replace``d, so a reader sees the
old file or the new one, never half of one (an interrupted command, a broken pipe, a full disk).

A cell written to another folder keeps its relative file paths (``part``, ``noise_profile``)
relative, rewritten from the new folder.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path
from typing import Any

import yaml

from screwdrive.spec.errors import UserError

#: Top-level keys of a cell file that hold paths relative to the file.
PATH_KEYS = ("part", "noise_profile")


class CellEditError(UserError, ValueError):
    pass


def _render(value: Any) -> str:
    """A value as one line of flow YAML."""
    return yaml.safe_dump(value, default_flow_style=True, sort_keys=False, width=10 ** 6).strip().removesuffix(
        "\n...").strip()


def _find(node: yaml.Node, key: str) -> tuple[yaml.Node, yaml.Node] | None:
    if isinstance(node, yaml.MappingNode):
        for k, v in node.value:
            if isinstance(k, yaml.ScalarNode) and k.value == key:
                return k, v
    return None


def _last_leaf_end(node: yaml.Node) -> int:
    """Where the last thing written inside ``node`` ends (a block mapping's own end mark runs on
    to the next token, past comments that belong to what follows)."""
    while isinstance(node, (yaml.MappingNode, yaml.SequenceNode)) and not node.flow_style and node.value:
        last = node.value[-1]
        node = last[1] if isinstance(node, yaml.MappingNode) else last
    return node.end_mark.index


def _set(text: str, keys: tuple[str, ...], value: Any, where: str) -> str:
    node = yaml.compose(text)
    if node is None:
        raise CellEditError(f"{where}: the file is empty")
    for i, key in enumerate(keys):
        if not isinstance(node, yaml.MappingNode):
            raise CellEditError(f"{where}: {'.'.join(keys[:i])} is not a mapping")
        found = _find(node, key)
        if found is None:
            rest: Any = value
            for k in reversed(keys[i + 1:]):
                rest = {k: rest}
            return _insert(text, node, key, rest)
        node = found[1]
    if isinstance(value, dict) and isinstance(node, yaml.MappingNode):
        for k, v in value.items():  # descend: keep the mapping's own layout and comments
            text = _set(text, (*keys, k), v, where)
        return text
    if isinstance(node, (yaml.MappingNode, yaml.SequenceNode)) and not node.flow_style:
        raise CellEditError(f"{where}: {'.'.join(keys)} is a block {type(node).__name__[:-4].lower()}; "
                            "write it in flow style ({...} or [...]) to have it calibrated in place")
    return text[:node.start_mark.index] + _render(value) + text[node.end_mark.index:]


def _insert(text: str, mapping: yaml.MappingNode, key: str, value: Any) -> str:
    entry = f"{key}: {_render(value)}"
    if mapping.flow_style:
        close = mapping.end_mark.index - 1  # the closing brace
        sep = ", " if mapping.value else ""
        return text[:close] + sep + entry + text[close:]
    if not mapping.value:
        raise CellEditError(f"cannot add {key!r} to an empty block mapping")
    indent = mapping.value[0][0].start_mark.column
    end = _last_leaf_end(mapping)
    nl = text.find("\n", end)
    if nl < 0:
        return text + "\n" + " " * indent + entry + "\n"
    return text[:nl + 1] + " " * indent + entry + "\n" + text[nl + 1:]


def _get(data: Any, keys: tuple[str, ...]) -> Any:
    for k in keys:
        data = data[k]
    return data


def edit_values(text: str, edits: dict[tuple[str, ...], Any], where: str = "cell") -> str:
    """``text`` with each key path set to its value (see the module docstring), checked by reading
    the result back."""
    for keys, value in edits.items():
        text = _set(text, keys, value, where)
    back = yaml.safe_load(text)
    for keys, value in edits.items():
        if _get(back, keys) != yaml.safe_load(_render(value)):
            raise CellEditError(f"{where}: {'.'.join(keys)} did not read back as written")
    return text


def rebased_paths(text: str, src: Path, dst: Path) -> dict[tuple[str, ...], Any]:
    """The edits that keep ``src``'s relative paths pointing at the same files from ``dst``."""
    data = yaml.safe_load(text) or {}
    out: dict[tuple[str, ...], Any] = {}
    if src.resolve().parent == dst.resolve().parent:
        return out
    for key in PATH_KEYS:
        rel = data.get(key)
        if isinstance(rel, str) and not Path(rel).is_absolute():
            target = (src.resolve().parent / rel).resolve()
            try:
                out[(key,)] = os.path.relpath(target, dst.resolve().parent)
            except ValueError:  # another drive: no relative path exists
                out[(key,)] = str(target)
    return out


def write_atomic(dst: Path, text: str, check=None) -> None:
    """Write ``text`` to ``dst`` through a temporary file in its folder and ``os.replace``;
    ``check(path)`` (e.g. reading it as a cell) runs on the temporary file first. On any failure
    the temporary file is removed and ``dst`` is what it was."""
    dst.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=dst.parent, prefix=f".{dst.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        if dst.exists():
            os.chmod(tmp, dst.stat().st_mode & 0o7777)
        else:
            os.chmod(tmp, 0o644)
        if check is not None:
            check(Path(tmp))
        os.replace(tmp, dst)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
