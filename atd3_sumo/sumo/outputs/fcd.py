"""``fcd.parquet``: SUMO's FCD output kept as Parquet, with SUMO's own column names."""

from __future__ import annotations


def fcd_schema():
    """Schema of ``fcd.parquet``: the one SUMO 1.28 gives its own Parquet FCD output."""
    import pyarrow as pa

    f32, f64, s = pa.float32(), pa.float64(), pa.string()
    return pa.schema([("timestep_time", f64), ("vehicle_id", s), ("vehicle_x", f64),
                      ("vehicle_y", f64), ("vehicle_angle", f32), ("vehicle_type", s),
                      ("vehicle_speed", f32), ("vehicle_pos", f32), ("vehicle_lane", s),
                      ("vehicle_edge", s), ("vehicle_slope", f32)])


def fcd_rows(table):
    """SUMO's FCD CSV block as fcd.parquet keeps it: the rows SUMO writes for a time step
    with no vehicle are dropped, and ``vehicle_edge`` (which SUMO leaves empty for vehicles
    on lanes) is the edge of ``vehicle_lane``."""
    import pyarrow.compute as pc

    table = table.filter(pc.is_valid(table["vehicle_id"]))
    edge = pc.replace_substring_regex(table["vehicle_lane"], pattern=r"_[0-9]+$",
                                      replacement="")
    return table.set_column(table.schema.get_field_index("vehicle_edge"), "vehicle_edge",
                            pc.coalesce(table["vehicle_edge"], edge))
