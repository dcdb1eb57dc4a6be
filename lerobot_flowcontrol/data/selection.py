"""Select the successful episodes of a recorded dataset for fine-tuning (pi0.5-FC).

Labels come from ``meta/flowcontrol_episodes.jsonl`` (written by the keyboard teleop: the
operator's mark, else the sim's success test; and by ``make-demos``), else from the per-frame
``next.success`` feature (an episode succeeded if any of its frames did).

Normalisation statistics: ``lerobot-train --policy.path=...`` replaces a checkpoint's normaliser
stats with the training dataset's. Fine-tuning on a success-only subset would then move the
policy's normalised action space, the space that steering inputs are written in, so by default
the output dataset carries the *base policy's* stats (``stats="base"``) and the fine-tuned policy
keeps the base's normalisation; ``stats="dataset"`` keeps LeRobot's stats of the selected
episodes instead.
"""

from __future__ import annotations

import json
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lerobot_flowcontrol.core.errors import InputNotFoundError, InvalidInputError, OutputExistsError

from .steer_log import EPISODES_FILE

STATS_CHOICES = ("base", "dataset")


class NoLabelsError(InvalidInputError):
    pass


@dataclass
class Selection:
    total: int
    successful: list[int]
    label_source: str

    @property
    def failed(self) -> list[int]:
        keep = set(self.successful)
        return [i for i in range(self.total) if i not in keep]


def episode_labels(root: str | Path) -> tuple[dict[int, bool], str]:
    """episode index -> success, and where the labels came from."""
    from lerobot.datasets.lerobot_dataset import LeRobotDatasetMetadata

    root = Path(root)
    side = root / EPISODES_FILE
    if side.is_file():
        labels: dict[int, bool] = {}
        for line in side.read_text().splitlines():
            if not line.strip():
                continue
            rec = json.loads(line)
            if rec.get("episode_index") is None or "success" not in rec:
                continue
            labels[int(rec["episode_index"])] = bool(rec["success"])
        if labels:
            return labels, str(side.relative_to(root))
    meta = LeRobotDatasetMetadata("local/selection", root=root)
    if "next.success" not in meta.features:
        raise NoLabelsError(
            f"{root} has no success labels (no {EPISODES_FILE}, no next.success feature). Record with "
            "--teleop.type=flowcontrol_keyboard (it attaches labels) or make the demos with lerobot-flowcontrol make-demos"
        )
    import pandas as pd

    frames = pd.concat(
        pd.read_parquet(p, columns=["episode_index", "next.success"])
        for p in sorted((root / "data").rglob("*.parquet"))
    )
    succ = frames["next.success"].map(lambda v: bool(np.asarray(v).any()))
    labels = {int(e): bool(s) for e, s in succ.groupby(frames["episode_index"]).any().items()}
    return labels, "next.success"


def select(root: str | Path) -> Selection:
    from lerobot.datasets.lerobot_dataset import LeRobotDatasetMetadata

    labels, source = episode_labels(root)
    total = LeRobotDatasetMetadata("local/selection", root=root).total_episodes
    return Selection(
        total=total, successful=sorted(e for e, ok in labels.items() if ok and e < total), label_source=source
    )


def base_policy_stats(policy_path: str | Path) -> dict[str, dict[str, list]]:
    """The normaliser stats saved with a checkpoint, as ``{feature: {stat: list}}``."""
    from safetensors.torch import load_file

    policy_path = Path(policy_path)
    files = sorted(policy_path.glob("policy_preprocessor_step_*_normalizer_processor.safetensors"))
    if not files:
        raise InputNotFoundError(
            f"{policy_path} has no normaliser stats (policy_preprocessor_step_*_normalizer_processor"
            ".safetensors); is it a LeRobot checkpoint's pretrained_model directory?"
        )
    # The saved normaliser also carries the base dataset's bookkeeping columns (index, timestamp,
    # ...); only the features the policy normalises define its normalised space.
    cfg_file = policy_path / "config.json"
    keep = None
    if cfg_file.is_file():
        cfg = json.loads(cfg_file.read_text())
        keep = set(cfg.get("input_features", {})) | set(cfg.get("output_features", {}))
    out: dict[str, dict[str, list]] = {}
    for k, v in load_file(str(files[0])).items():
        feat, stat = k.rsplit(".", 1)
        if keep is None or feat in keep:
            out.setdefault(feat, {})[stat] = v.tolist()
    return out


def write_stats(root: Path, stats: dict[str, dict[str, list]]) -> list[str]:
    path = root / "meta" / "stats.json"
    current = json.loads(path.read_text()) if path.is_file() else {}
    for feat, st in stats.items():
        current.setdefault(feat, {}).update(st)
    path.write_text(json.dumps(current, indent=2))
    return sorted(stats)


def select_successful(
    src: str | Path,
    dst: str | Path,
    *,
    base_policy: str | Path | None = None,
    stats: str = "base",
    repo_id: str | None = None,
    overwrite: bool = False,
) -> dict:
    """Write the successful episodes of ``src`` to ``dst``; returns counts and what was done."""
    from lerobot.datasets.dataset_tools import delete_episodes
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    src, dst = Path(src), Path(dst)
    if stats not in STATS_CHOICES:
        raise InvalidInputError(f"stats must be one of {STATS_CHOICES}, got {stats!r}")
    if stats == "base" and base_policy is None:
        raise InvalidInputError(
            "pass --base-policy CKPT: the fine-tune keeps that policy's normalisation (so steering's "
            "normalised space is unchanged); or pass --stats dataset to use the selected episodes' stats"
        )
    if not (src / "meta" / "info.json").is_file():
        raise InputNotFoundError(f"{src} is not a LeRobotDataset (no meta/info.json)")
    if dst.exists():
        if not overwrite:
            raise OutputExistsError(f"{dst} exists; pass --overwrite to replace it")
        shutil.rmtree(dst)
    base = base_policy_stats(base_policy) if stats == "base" else None
    sel = select(src)
    if not sel.successful:
        raise InvalidInputError(
            f"{src}: none of its {sel.total} episodes is labelled successful ({sel.label_source}); "
            "nothing to fine-tune on"
        )
    ds = LeRobotDataset(repo_id or "local/selection_src", root=src)
    if sel.failed:
        delete_episodes(ds, sel.failed, output_dir=dst, repo_id=repo_id or f"local/{dst.name}")
    else:
        shutil.copytree(src, dst)
    side = src / EPISODES_FILE
    if side.is_file():
        new_index = {old: new for new, old in enumerate(sel.successful)}
        lines = []
        for line in side.read_text().splitlines():
            if line.strip():
                rec = json.loads(line)
                if rec.get("episode_index") in new_index:
                    rec["source_episode_index"] = rec["episode_index"]
                    rec["episode_index"] = new_index[rec["episode_index"]]
                    lines.append(json.dumps(rec))
        (dst / EPISODES_FILE).write_text("\n".join(lines) + "\n")
    stats_of = write_stats(dst, base) if base is not None else []
    report = {
        "source": str(src),
        "output": str(dst),
        "episodes": sel.total,
        "successful": len(sel.successful),
        "failed": len(sel.failed),
        "label_source": sel.label_source,
        "stats": stats,
        "stats_from": str(base_policy) if base is not None else "selected episodes",
        "stats_features": stats_of,
    }
    (dst / "meta" / "flowcontrol_selection.json").write_text(json.dumps(report, indent=2))
    return report
