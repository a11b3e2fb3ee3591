"""Input and output: the case file (TOML → validated case) and the output contract."""
