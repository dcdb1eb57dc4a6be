"""Checkpoints shipped inside the package (``lerobot-flowcontrol checkpoint NAME`` prints the path)."""

from __future__ import annotations

from pathlib import Path

from lerobot_flowcontrol.core.errors import InputNotFoundError

ROOT = Path(__file__).parents[1] / "assets" / "checkpoints"


def available_checkpoints() -> list[str]:
    if not ROOT.is_dir():
        return []
    return sorted(p.name for p in ROOT.iterdir() if (p / "config.json").is_file())


def checkpoint_path(name: str) -> Path:
    path = ROOT / name
    if not (path / "config.json").is_file():
        have = ", ".join(available_checkpoints()) or "none"
        raise InputNotFoundError(f"no shipped checkpoint named {name!r} (shipped: {have})")
    return path
