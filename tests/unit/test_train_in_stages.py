"""scripts/train_in_stages.py: the data check that stops a stage on other data, and the loss log."""

from __future__ import annotations

import importlib.util
import io
import json
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from PIL import Image

SCRIPT = Path(__file__).parents[2] / "scripts" / "train_in_stages.py"


@pytest.fixture(scope="module")
def stages():
    spec = importlib.util.spec_from_file_location("train_in_stages", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _dataset(root: Path, state: list[float], pixels: np.ndarray, compress: int = 6) -> Path:
    """A LeRobotDataset's data file as LeRobot stores images: a struct of PNG bytes and a path."""
    (root / "data" / "chunk-000").mkdir(parents=True)
    buf = io.BytesIO()
    Image.fromarray(pixels).save(buf, format="PNG", compress_level=compress)
    table = pa.table(
        {
            "observation.state": state,
            "observation.images.scene": [{"bytes": buf.getvalue(), "path": None}] * len(state),
        }
    )
    pq.write_table(table, root / "data" / "chunk-000" / "file-000.parquet")
    return root


def test_the_data_hashes_follow_values_and_pixels_not_encodings(stages, tmp_path):
    pixels = np.arange(4 * 4 * 3, dtype=np.uint8).reshape(4, 4, 3)
    base = stages.dataset_hashes(_dataset(tmp_path / "a", [0.0, 1.0], pixels))
    # The same pixels encoded otherwise: the same hashes.
    assert stages.dataset_hashes(_dataset(tmp_path / "b", [0.0, 1.0], pixels, compress=1)) == base
    other_value = stages.dataset_hashes(_dataset(tmp_path / "c", [0.0, 1.5], pixels))
    assert other_value["numbers"] != base["numbers"] and other_value["images"] == base["images"]
    moved = pixels.copy()
    moved[0, 0, 0] += 1
    other_pixel = stages.dataset_hashes(_dataset(tmp_path / "d", [0.0, 1.0], moved))
    assert other_pixel["images"] != base["images"] and other_pixel["numbers"] == base["numbers"]


def test_a_stage_on_other_data_stops_before_training(stages, tmp_path, monkeypatch):
    pixels = np.zeros((4, 4, 3), dtype=np.uint8)
    _dataset(tmp_path / "data", [0.0, 1.0], pixels)
    (tmp_path / "data" / "meta").mkdir()
    (tmp_path / "data" / "meta" / "info.json").write_text("{}")
    monkeypatch.setattr(stages, "REPO", tmp_path)
    run = {"data": [], "dataset": "data"}
    hashes = stages.prepare_data(run, {})
    assert stages.prepare_data(run, {"data_sha256": hashes}) == hashes
    with pytest.raises(SystemExit, match=r"differs from the run's \(numbers\)"):
        stages.prepare_data(run, {"data_sha256": {**hashes, "numbers": "0" * 64}, "versions": {}})


def test_the_loss_log_gets_each_line_s_step_from_its_order(stages, tmp_path, monkeypatch):
    """LeRobot prints step 1050 as "1K": the step of a logged loss is read from the line's order."""
    monkeypatch.setattr(stages, "REPO", tmp_path)
    ckpt = tmp_path / "out" / "checkpoints" / "001500"
    (ckpt / "pretrained_model").mkdir(parents=True)
    (ckpt / "training_state").mkdir()
    (ckpt / "pretrained_model" / "train_config.json").write_text(json.dumps({"log_freq": 250}))
    (ckpt / "training_state" / "training_step.json").write_text(json.dumps({"step": 1500}))
    (tmp_path / "out" / "checkpoints" / "last").symlink_to("001500")
    log = tmp_path / "stage.log"
    log.write_text(
        "".join(
            f"INFO step:{'1K' if s >= 1000 else s} smpl:9K loss:{s / 1e4:.3f} grdn:1 lr:1.0e-04\n"
            for s in (1000, 1250, 1500, 1750)
        )
    )
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    assert stages.save_stage({"output_dir": "out"}, run_dir, log, first_step=750) == 1500
    rows = (run_dir / "loss.csv").read_text().splitlines()
    # 750 + 250 k; the line past the checkpoint's step is not the run's.
    assert rows == ["step,loss,lr", "1000,0.1,0.0001", "1250,0.125,0.0001", "1500,0.15,0.0001"]
    assert (run_dir / "checkpoint" / "training_state" / "training_step.json").exists()
