"""The run layer: the simulation (time integration), run files, the file runner and its
progress line (imports the analysis, case-file and model layers)."""
