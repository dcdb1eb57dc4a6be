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


def policy_path(name_or_path: str) -> str:
    """A checkpoint directory, or a shipped checkpoint's name, as a directory path."""
    if Path(name_or_path).is_dir():
        return str(name_or_path)
    if name_or_path in available_checkpoints():
        return str(checkpoint_path(name_or_path))
    raise InputNotFoundError(
        f"--policy {name_or_path!r} is neither a checkpoint directory nor a shipped checkpoint "
        f"({', '.join(available_checkpoints())})"
    )
