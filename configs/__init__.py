"""The shipped robot configs (`robots/`) and simulated streets (`worlds/`): package data, so an installed `gope`
finds its defaults from any directory."""
