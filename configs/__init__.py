"""Shipped configurations (YAML) and frame layouts (DBC), installed as ``arcnn_hil_configs``."""
from pathlib import Path

CONFIG_DIR = Path(__file__).resolve().parent
