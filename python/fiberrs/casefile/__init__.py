"""The case-file layer: TOML reading and writing, the file schema, the catalogue of named
cases (imports the model layer only)."""
