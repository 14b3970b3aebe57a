"""The plotting layer: figures and movies of results and sweep tables (imports the run,
analysis and model layers; matplotlib is imported on first use)."""
