"""Fleet: many runs processed in a batch (Dask) into one condition store (Parquet, DuckDB)."""
