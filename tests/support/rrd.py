"""Reading recordings back for the tracing tests (rerun 0.41: ``rerun.chunk.RrdReader``)."""

from __future__ import annotations

import os
import re
import shutil
import sys
from collections import defaultdict
from pathlib import Path

import rerun as rr


def unescape(path: str) -> str:
    return re.sub(r"\\(.)", r"\1", path)


def _column(col) -> list:
    import pyarrow as pa

    if pa.types.is_duration(col.type) or pa.types.is_timestamp(col.type):  # ns: as seconds
        return [None if v is None else v / 1e9 for v in col.cast(pa.int64()).to_pylist()]
    return col.to_pylist()


def read_rrd(path: Path) -> dict[str, list[dict]]:
    """Entity path (unescaped, no leading '/') -> rows, each a dict of column -> value."""
    out: dict[str, list[dict]] = defaultdict(list)
    for chunk in rr.chunk.RrdReader(str(path)).store().stream():
        batch = chunk.to_record_batch()
        cols = [c for c in batch.schema.names if c not in ("log_time", "rerun.controls.RowId")]
        data = {c: _column(batch.column(c)) for c in cols}
        for i in range(batch.num_rows):
            out[unescape(str(chunk.entity_path)).lstrip("/")].append({c: data[c][i] for c in cols})
    for rows in out.values():
        rows.sort(key=lambda r: (r.get("tick") is not None, r.get("tick") or 0))
    return dict(out)


def rows_with(rec: dict, entity: str, column: str) -> list[dict]:
    return [r for r in rec.get(entity, []) if r.get(column) is not None]


def rerun_cli() -> str | None:
    here = Path(sys.executable).parent / "rerun"
    return str(here) if here.exists() else shutil.which("rerun")


def cli_env(tmp: Path) -> dict:
    """The first rerun CLI run writes under $HOME: keep it in the test's folder."""
    home = tmp / "home"
    home.mkdir(exist_ok=True)
    return {**os.environ, "HOME": str(home), "XDG_CONFIG_HOME": str(home / ".config"),
            "XDG_DATA_HOME": str(home / ".local/share"), "RERUN_ANALYTICS": "off"}
