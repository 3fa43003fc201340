"""The shipped robot configs (`robots/`) and simulated streets (`worlds/`): package data, so an installed `gope`
finds its defaults from any directory."""

from pathlib import Path

CONFIG_ROOT = Path(__file__).resolve().parent
ROBOT_CONFIG_DIR = CONFIG_ROOT / "robots"
WORLD_DIR = CONFIG_ROOT / "worlds"
DEFAULT_ROBOT_CONFIG = ROBOT_CONFIG_DIR / "sim.yaml"
DEFAULT_WORLD = WORLD_DIR / "kwanjeong_sim.yaml"

# The keys every file of each kind has (the sections' required keys: tests/app/test_input_fuzz.py checks they agree):
# a file given as one kind that has the other's keys is named as what it is. Here, not beside the sections, so that
# reading a robot config never imports the simulator's world (and numpy with it).
ROBOT_CONFIG_KEYS = ("name", "camera", "base")
WORLD_FILE_KEYS = ("name", "facades", "walkable_area", "start_grid")
