"""A faster frame reader for small LeRobotDatasets, used by ``lerobot-flowcontrol train``.

LeRobot 0.7's reader gathers a batch from Arrow in one read per column (0.6 deep-copied the feature
schema per item, 0.4 s per batch of 128); what is left is the Arrow gather and its conversion to
torch, per batch. Here the parquet frames are loaded once into torch tensors and served through
the access patterns LeRobot 0.7's ``DatasetReader`` uses (a list of rows, a one-column view of a
list of rows, ``.format``; and the row and column of older readers); the items that come out are
the same tensors, dtypes included (``tests/unit/test_smallflow.py`` checks it, one by one and as a
batch). Measured in docs/benchmarks.md: 1.2x LeRobot's samples/s on state-only data, more with
images stored as images.

Camera frames stored as images (``make-demos --images image``) are decoded once and kept as
uint8, and turned into LeRobot's float [0, 1] CHW tensors per item, up to
:data:`MAX_IMAGE_BYTES`; datasets with videos, or with more image bytes than that, keep LeRobot's
reader.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence

import numpy as np
import torch

from lerobot_flowcontrol.core.errors import InvalidInputError, InvalidTypeError

log = logging.getLogger(__name__)

#: Decoded uint8 camera frames kept in memory at most (a 32 px two-camera frame is 6 KB).
MAX_IMAGE_BYTES = 4 * 2**30


class _Images:
    """uint8 (N, C, H, W) frames served as LeRobot serves decoded images: float32 in [0, 1]."""

    def __init__(self, frames: torch.Tensor):
        self.frames = frames

    def __len__(self) -> int:
        return len(self.frames)

    def __getitem__(self, idx):
        return self.frames[idx].float().div(255)


class InMemoryFrames:
    """The frames of a LeRobotDataset as one tensor per column, indexed like ``datasets.Dataset``."""

    def __init__(self, columns: dict[str, torch.Tensor | list | _Images]):
        lengths = {len(v) for v in columns.values()}
        if len(lengths) != 1:
            raise InvalidInputError(f"columns have different lengths: {sorted(lengths)}")
        self.columns = columns
        self._len = lengths.pop()

    @classmethod
    def from_hf(cls, hf_dataset) -> InMemoryFrames:
        from datasets import Image

        whole = hf_dataset.with_format("torch")[:]
        columns: dict[str, torch.Tensor | list | _Images] = {}
        for name in hf_dataset.column_names:
            v = whole[name]
            if isinstance(hf_dataset.features[name], Image):
                v = v if torch.is_tensor(v) else torch.stack(list(v))
                if v.shape[1] not in (1, 3):  # older `datasets` give HWC; LeRobot serves CHW
                    v = v.permute(0, 3, 1, 2)
                columns[name] = _Images(v.contiguous())
            else:
                columns[name] = v if torch.is_tensor(v) else list(v)
        frames = cls(columns)
        # Arrow's torch format and LeRobot's per-row transform must agree; check on real rows.
        for i in {0, len(frames) // 2, len(frames) - 1}:
            ours, theirs = frames[i], hf_dataset[i]
            for name, ref in theirs.items():
                got = ours[name]
                same = (
                    torch.is_tensor(ref)
                    and torch.is_tensor(got)
                    and got.dtype == ref.dtype
                    and got.shape == ref.shape
                    and torch.equal(got, ref)
                ) or (not torch.is_tensor(ref) and got == ref)
                if not same:
                    raise InvalidInputError(
                        f"in-memory frames differ from LeRobot's at row {i}, column {name!r}; "
                        "train with plain lerobot-train instead"
                    )
        return frames

    @property
    def column_names(self) -> list[str]:
        return list(self.columns)

    @property
    def format(self) -> dict:
        """As ``datasets.Dataset.format``: LeRobot 0.7's reader reads the transform there to know when
        its cached column views are stale. The tensors are already LeRobot's: no transform."""
        return {"type": None, "format_kwargs": {}, "columns": self.column_names, "output_all_columns": False}

    def select_columns(self, column_names: str | list[str]) -> InMemoryFrames:
        """A view on some columns (LeRobot 0.7's reader gathers a delta window through one), sharing
        the tensors."""
        names = [column_names] if isinstance(column_names, str) else list(column_names)
        return InMemoryFrames({k: self.columns[k] for k in names})

    def __len__(self) -> int:
        return self._len

    def __getitem__(self, key):
        if isinstance(key, str):
            return _Column(self.columns[key])
        if isinstance(key, int):
            return {k: v[key] for k, v in self.columns.items()}
        if isinstance(key, Sequence) or torch.is_tensor(key):
            idx = list(key) if not torch.is_tensor(key) else key.tolist()
            return {
                k: (v[idx] if torch.is_tensor(v) or isinstance(v, _Images) else [v[i] for i in idx])
                for k, v in self.columns.items()
            }
        raise InvalidTypeError(f"cannot index frames with {type(key).__name__}")


class _Column:
    """A column view: ``col[list]`` gives a list of per-frame tensors, as LeRobot's reader stacks them."""

    def __init__(self, values):
        self.values = values

    def __len__(self) -> int:
        return len(self.values)

    def __getitem__(self, idx):
        if isinstance(idx, int):
            return self.values[idx]
        idx = list(idx)
        if torch.is_tensor(self.values) or isinstance(self.values, _Images):
            return list(self.values[idx].unbind(0))
        return [self.values[i] for i in idx]


def preload(dataset) -> bool:
    """Swap a LeRobotDataset's frame reader for :class:`InMemoryFrames`; returns whether it did."""
    meta = getattr(dataset, "meta", None)
    reader = getattr(dataset, "reader", None)
    if meta is None or reader is None or getattr(reader, "hf_dataset", None) is None:
        return False
    if meta.video_keys:
        log.info("dataset has videos %s: keeping LeRobot's reader", meta.video_keys)
        return False
    image_bytes = meta.total_frames * sum(int(np.prod(meta.features[k]["shape"])) for k in meta.camera_keys)
    if image_bytes > MAX_IMAGE_BYTES:
        log.info("dataset's images take %.1f GB decoded: keeping LeRobot's reader", image_bytes / 2**30)
        return False
    reader.hf_dataset = InMemoryFrames.from_hf(reader.hf_dataset)
    log.info("preloaded %d frames into memory", len(reader.hf_dataset))
    return True
