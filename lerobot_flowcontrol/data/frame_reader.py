"""A faster frame reader for small state-only LeRobotDatasets, used by ``lerobot-flowcontrol train``.

LeRobot reads every training item through Hugging Face ``datasets`` column views; each view
deep-copies the feature schema, which costs milliseconds per item with an action chunk and an
observation history (docs/benchmarks.md). A 1 M parameter policy trains in a fraction of that, so a
plain ``lerobot-train`` run spends most of its time in the reader. Here the parquet frames are loaded once into torch tensors and served through
the same three access patterns LeRobot's ``DatasetReader`` uses (row, column, list of rows); the
items that come out are the same tensors, dtypes included (``tests/unit/test_smallflow.py`` checks it).
Datasets with cameras keep LeRobot's reader: their frames do not fit in memory as tensors.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence

import torch

from lerobot_flowcontrol.core.errors import InvalidInputError, InvalidTypeError

log = logging.getLogger(__name__)


class InMemoryFrames:
    """The frames of a LeRobotDataset as one tensor per column, indexed like ``datasets.Dataset``."""

    def __init__(self, columns: dict[str, torch.Tensor | list]):
        lengths = {len(v) for v in columns.values()}
        if len(lengths) != 1:
            raise InvalidInputError(f"columns have different lengths: {sorted(lengths)}")
        self.columns = columns
        self._len = lengths.pop()

    @classmethod
    def from_hf(cls, hf_dataset) -> InMemoryFrames:
        whole = hf_dataset.with_format("torch")[:]
        columns: dict[str, torch.Tensor | list] = {}
        for name in hf_dataset.column_names:
            v = whole[name]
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
                k: (v[idx] if torch.is_tensor(v) else [v[i] for i in idx]) for k, v in self.columns.items()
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
        if torch.is_tensor(self.values):
            return list(self.values[idx].unbind(0))
        return [self.values[i] for i in idx]


def preload(dataset) -> bool:
    """Swap a LeRobotDataset's frame reader for :class:`InMemoryFrames`; returns whether it did."""
    meta = getattr(dataset, "meta", None)
    reader = getattr(dataset, "reader", None)
    if meta is None or reader is None or getattr(reader, "hf_dataset", None) is None:
        return False
    if meta.camera_keys:
        log.info("dataset has cameras %s: keeping LeRobot's reader", meta.camera_keys)
        return False
    reader.hf_dataset = InMemoryFrames.from_hf(reader.hf_dataset)
    log.info("preloaded %d frames into memory", len(reader.hf_dataset))
    return True
