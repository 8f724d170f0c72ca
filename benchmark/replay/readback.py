"""Read a recording back (rerun's chunk API): rows per entity, for tests, scripts and summaries.

    rows = read_rows("run/rrd/k20_MakeBreakfast_open_s0_i2.rrd")
    rows["/log"]  # [{"step": 3, "TextLog:text": ["helper: Open(Fridge_0) ok ..."], ...}, ...]

Each row is one rerun row as a dict: the `step` index (absent for static rows, which carry
`"static": True`), other timelines (durations and timestamps as integer nanoseconds) and one entry
per component column named `Archetype:component`, holding the row's batch as a list. Rows are
ordered by `timeline`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any


def read_rows(path: str | Path, timeline: str = "step") -> dict[str, list[dict[str, Any]]]:
    """Every row of the first recording in a .rrd file, grouped by entity path."""
    import pyarrow as pa
    from rerun.chunk import RrdReader

    out: dict[str, list[dict[str, Any]]] = {}
    for chunk in RrdReader(Path(path)).stream():
        batch = chunk.to_record_batch()
        for i, field in enumerate(batch.schema):  # time columns as integers (nanoseconds)
            if pa.types.is_timestamp(field.type) or pa.types.is_duration(field.type):
                batch = batch.set_column(i, field.name, batch.column(i).cast(pa.int64()))
        static = chunk.is_static
        for row in batch.to_pylist():
            row.pop("rerun.controls.RowId", None)
            if static:
                row["static"] = True
            out.setdefault(chunk.entity_path, []).append(row)
    for rows in out.values():
        rows.sort(key=lambda r: -1 if r.get("static") else r.get(timeline, -1))
    return out


def blueprint_count(path: str | Path) -> int:
    """How many blueprint stores a .rrd/.rbl file holds."""
    from rerun.chunk import RrdReader

    return len(RrdReader(Path(path)).blueprints())
