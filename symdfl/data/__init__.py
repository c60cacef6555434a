"""Case data: the data model, the TOML case format and the built-in cases."""
