"""The shipped robot configs (`robots/`) and simulated streets (`worlds/`): package data, so an installed `gope`
finds its defaults from any directory."""

from pathlib import Path

CONFIG_ROOT = Path(__file__).resolve().parent
ROBOT_CONFIG_DIR = CONFIG_ROOT / "robots"
WORLD_DIR = CONFIG_ROOT / "worlds"
DEFAULT_ROBOT_CONFIG = ROBOT_CONFIG_DIR / "sim.yaml"
DEFAULT_WORLD = WORLD_DIR / "kwanjeong_sim.yaml"
