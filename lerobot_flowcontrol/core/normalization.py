"""The policy's own action normaliser, read from its checkpoint, so steering inputs given in the
robot's units land in the same normalised space the flow model samples in.

LeRobot keeps normalisation in the processor pipelines, not in the policy; the stats live in the
``normalizer_processor`` step's safetensors file beside ``policy_preprocessor.json``. Reading that
file directly (instead of rebuilding the whole pipeline) works offline even when the pipeline's
tokenizer step names a hub tokenizer.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import torch
from torch import Tensor

from lerobot_flowcontrol.core.errors import InvalidInputError

ACTION_KEY = "action"
# The LeRobot feature type whose norm_map entry normalises each key.
_FEATURE_TYPES = {ACTION_KEY: "ACTION", "observation.state": "STATE"}
_EPS = 1e-8


@dataclass
class ActionNormalizer:
    """Affine map from raw action units to the policy's normalised action space (and back); the
    same map serves ``observation.state`` (read with ``feature="observation.state"``).

    ``mode`` is a LeRobot ``NormalizationMode`` value: ``QUANTILES`` (pi0.5:
    ``2 (x - q01) / (q99 - q01) - 1``), ``QUANTILE10``, ``MEAN_STD``, ``MIN_MAX`` or ``IDENTITY``.
    """

    mode: str
    stats: dict[str, Tensor]

    def _lo_hi(self) -> tuple[Tensor, Tensor]:
        keys = {"QUANTILES": ("q01", "q99"), "QUANTILE10": ("q10", "q90"), "MIN_MAX": ("min", "max")}[
            self.mode
        ]
        missing = [k for k in keys if k not in self.stats]
        if missing:
            raise InvalidInputError(f"action stats lack {missing} needed for {self.mode} normalisation")
        return self.stats[keys[0]], self.stats[keys[1]]

    @property
    def dim(self) -> int | None:
        for v in self.stats.values():
            return int(v.shape[-1])
        return None

    def _cached(self, like: Tensor) -> tuple[Tensor, Tensor]:
        """(lo or mean, range or std) on ``like``'s dtype and device, made once: this runs every chunk."""
        key = (like.dtype, like.device)
        cache = self.__dict__.setdefault("_stats_cache", {})
        if key not in cache:
            if self.mode == "MEAN_STD":
                a, b = self.stats["mean"], self.stats["std"] + _EPS
            else:
                lo, hi = self._lo_hi()
                a, b = lo, torch.clamp(hi - lo, min=_EPS)
            cache[key] = (a.to(like), b.to(like))
        return cache[key]

    def normalize(self, x: Tensor) -> Tensor:
        if self.mode == "IDENTITY":
            return x
        a, b = self._cached(x)
        if self.mode == "MEAN_STD":
            return (x - a) / b
        return 2 * (x - a) / b - 1

    def unnormalize(self, y: Tensor) -> Tensor:
        if self.mode == "IDENTITY":
            return y
        if self.mode == "MEAN_STD":
            return y * (self.stats["std"].to(y) + _EPS) + self.stats["mean"].to(y)
        lo, hi = (s.to(y) for s in self._lo_hi())
        return (y + 1) / 2 * torch.clamp(hi - lo, min=_EPS) + lo

    @classmethod
    def from_stats(cls, stats: dict[str, dict[str, Tensor]], mode: str) -> ActionNormalizer:
        if ACTION_KEY not in stats:
            raise InvalidInputError(
                "dataset stats have no 'action' entry; steering needs the action statistics"
            )
        return cls(
            mode=str(getattr(mode, "value", mode)),
            stats={k: torch.as_tensor(v).float() for k, v in stats[ACTION_KEY].items()},
        )

    @classmethod
    def from_pretrained_dir(
        cls,
        path: str | Path,
        config_filename: str = "policy_preprocessor.json",
        feature: str = ACTION_KEY,
    ) -> ActionNormalizer | None:
        """Read ``feature``'s stats (the action's, or ``observation.state``'s) from a saved
        preprocessor; None if the checkpoint has none."""
        from safetensors.torch import load_file

        path = Path(path)
        cfg_file = path / config_filename
        if not cfg_file.is_file():
            return None
        pipeline = json.loads(cfg_file.read_text())
        for step in pipeline.get("steps", []):
            if step.get("registry_name") != "normalizer_processor" or "state_file" not in step:
                continue
            norm_map = step.get("config", {}).get("norm_map", {})
            mode = norm_map.get(_FEATURE_TYPES.get(feature, "ACTION"), "IDENTITY")
            flat = load_file(str(path / step["state_file"]))
            stats = {k.removeprefix(feature + "."): v for k, v in flat.items() if k.startswith(feature + ".")}
            stats = {k: v for k, v in stats.items() if "." not in k}
            if not stats and mode != "IDENTITY":
                return None
            return cls(mode=mode, stats=stats)
        return None
