#!/usr/bin/env python
"""A checkpoint's weights with a changed config and processors rebuilt for it, to train on from.

``lerobot-train --policy.path=X`` loads X's processors as saved, so a config change that alters the
pipeline (``--policy.tcp_features``, ``--policy.prompt_state_features``) does not reach them. This
writes DST with SRC's weights, SRC's config with the given fields changed, and processors built
from that config and the dataset's stats; then ``lerobot-train --policy.path=DST`` trains on.

    python scripts/warm_start.py SRC DST --dataset-root data/two_block_cams --set tcp_features=true \
        'normalization_mapping={"VISUAL": "IDENTITY", "STATE": "QUANTILES", "ENV": "MIN_MAX", "ACTION": "QUANTILES"}'
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import shutil
import typing
from pathlib import Path


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("src", help="checkpoint directory (config.json, model.safetensors)")
    p.add_argument("dst", help="new checkpoint directory (refused if it exists)")
    p.add_argument("--dataset-root", required=True, help="the training dataset (its stats)")
    p.add_argument("--set", nargs="*", default=[], metavar="FIELD=JSON", help="config fields to change")
    a = p.parse_args()
    import draccus
    from lerobot.configs import PreTrainedConfig
    from lerobot.datasets.lerobot_dataset import LeRobotDatasetMetadata
    from lerobot.policies.factory import make_pre_post_processors

    from lerobot_flowcontrol.plugin import register

    register()
    src, dst = Path(a.src), Path(a.dst)
    if dst.exists():
        p.error(f"{dst} exists")
    cfg = PreTrainedConfig.from_pretrained(src)
    fields = {f.name for f in dataclasses.fields(cfg)}
    hints = typing.get_type_hints(type(cfg))
    for item in a.set:
        name, _, value = item.partition("=")
        if name not in fields:
            p.error(f"--set {item}: the {cfg.type} config has no field {name!r}")
        setattr(cfg, name, draccus.decode(hints[name], json.loads(value)))
    cfg.__post_init__()
    dst.mkdir(parents=True)
    cfg.save_pretrained(dst)
    shutil.copy(src / "model.safetensors", dst / "model.safetensors")
    meta = LeRobotDatasetMetadata("local/warm_start", root=a.dataset_root)
    pre, post = make_pre_post_processors(cfg, dataset_stats=meta.stats)
    pre.save_pretrained(dst)
    post.save_pretrained(dst)
    print(f"wrote {dst}: {src}'s weights, processors {[type(s).__name__ for s in pre.steps]}")


if __name__ == "__main__":
    main()
