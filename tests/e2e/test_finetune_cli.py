"""Fine-tune pipeline pieces: episode selection (labels, base stats, refusals) and simulated operators."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from lerobot_flowcontrol.data.demos import DemoConfig, make_demos

BIN = Path(sys.executable).parent

ENV = dict(os.environ, HF_HUB_OFFLINE="1", MUJOCO_GL="egl")


def _base_policy(tmp_path: Path, dataset_root: Path) -> Path:
    """A small smallflow_fc checkpoint with processors made from a dataset's stats (untrained)."""
    from lerobot.configs import FeatureType, PolicyFeature
    from lerobot.datasets.lerobot_dataset import LeRobotDatasetMetadata
    from lerobot.policies.factory import make_pre_post_processors

    from lerobot_flowcontrol.policies.smallflow_fc.configuration_smallflow_fc import SmallFlowFCConfig
    from lerobot_flowcontrol.policies.smallflow_fc.modeling_smallflow_fc import SmallFlowFCPolicy

    meta = LeRobotDatasetMetadata("local/x", root=dataset_root)
    env_dim = meta.features["observation.environment_state"]["shape"][0]
    cfg = SmallFlowFCConfig(
        input_features={
            "observation.state": PolicyFeature(FeatureType.STATE, (8,)),
            "observation.environment_state": PolicyFeature(FeatureType.ENV, (env_dim,)),
        },
        output_features={"action": PolicyFeature(FeatureType.ACTION, (8,))},
        device="cpu",
        width=32,
        depth=1,
    )
    stats = {
        k: {
            s: np.asarray(v) * 1.5 if s in ("q01", "q99") and k == "action" else np.asarray(v)
            for s, v in st.items()
        }
        for k, st in meta.stats.items()
    }  # distinct from the subset's stats, so the test can tell them apart
    pre, post = make_pre_post_processors(cfg, dataset_stats=stats)
    out = tmp_path / "base"
    SmallFlowFCPolicy(cfg).save_pretrained(out)
    pre.save_pretrained(out)
    post.save_pretrained(out)
    return out


def _labels(root: Path) -> list[bool]:
    recs = [
        json.loads(x)
        for x in (root / "meta" / "flowcontrol_episodes.jsonl").read_text().splitlines()
        if x.strip()
    ]
    return [r["success"] for r in recs if r.get("episode_index") is not None]


def _select_successful(src: Path, dst: Path, base: Path) -> subprocess.CompletedProcess:
    """``lerobot-flowcontrol select-successful SRC DST --base-policy BASE``, output captured."""
    cmd = [
        str(BIN / "lerobot-flowcontrol"),
        "select-successful",
        str(src),
        str(dst),
        "--base-policy",
        str(base),
    ]
    return subprocess.run(cmd, capture_output=True, text=True, env=ENV)


@pytest.fixture(scope="module")
def mixed_demos(tmp_path_factory):
    root = tmp_path_factory.mktemp("sel") / "mixed"
    make_demos(
        DemoConfig(
            task="marker_bowl",
            episodes=6,
            out=str(root),
            images="none",
            wrong_marker_prob=0.5,
            keep_failed=True,
            seed=0,
        ),
        progress=False,
    )
    labels = _labels(root)
    assert 0 < sum(labels) < len(labels), labels  # both outcomes present
    return root


def test_select_successful_keeps_successes_and_the_base_stats(mixed_demos, tmp_path):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset
    from safetensors.torch import load_file

    base = _base_policy(tmp_path, mixed_demos)
    dst = tmp_path / "ok"
    r = _select_successful(mixed_demos, dst, base)
    assert r.returncode == 0, r.stderr[-2000:]
    n_ok = sum(_labels(mixed_demos))
    assert f"kept {n_ok} of 6 episodes" in r.stdout
    ds = LeRobotDataset("local/ok", root=dst)
    assert ds.meta.total_episodes == n_ok
    assert all(_labels(dst)) and len(_labels(dst)) == n_ok
    # every kept episode ends with the red marker in the bowl (the sim's own label)
    ends = ds.meta.episodes["dataset_to_index"]
    assert all(bool(ds.hf_dataset[int(e) - 1]["next.success"]) for e in ends)
    norm = load_file(str(next(base.glob("policy_preprocessor_step_*_normalizer_processor.safetensors"))))
    stats = json.loads((dst / "meta" / "stats.json").read_text())
    assert np.allclose(stats["action"]["q01"], norm["action.q01"].numpy())
    assert np.allclose(stats["action"]["q99"], norm["action.q99"].numpy())


def test_select_successful_refuses_clearly(mixed_demos, tmp_path):
    cmd = [str(BIN / "lerobot-flowcontrol"), "select-successful"]
    r = subprocess.run(cmd + [str(mixed_demos), str(tmp_path / "a")], capture_output=True, text=True, env=ENV)
    assert r.returncode == 1 and "--base-policy" in r.stderr and "Traceback" not in r.stderr
    none_ok = tmp_path / "none_ok"
    make_demos(
        DemoConfig(
            task="marker_bowl",
            episodes=2,
            out=str(none_ok),
            images="none",
            wrong_marker_prob=1.0,
            keep_failed=True,
        ),
        progress=False,
    )
    r = subprocess.run(
        cmd + [str(none_ok), str(tmp_path / "b"), "--stats", "dataset"],
        capture_output=True,
        text=True,
        env=ENV,
    )
    assert r.returncode == 1 and "none of its 2 episodes is labelled successful" in r.stderr
    (none_ok / "meta" / "flowcontrol_episodes.jsonl").unlink()
    from lerobot.datasets.dataset_tools import remove_feature
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    remove_feature(
        LeRobotDataset("local/n", root=none_ok), "next.success", output_dir=tmp_path / "unlabelled"
    )
    r = subprocess.run(
        cmd + [str(tmp_path / "unlabelled"), str(tmp_path / "c"), "--stats", "dataset"],
        capture_output=True,
        text=True,
        env=ENV,
    )
    assert r.returncode == 1 and "no success labels" in r.stderr


@pytest.mark.slow
def test_pi05_fc_finetune_config_trains_the_expert_only_and_keeps_base_stats(pi05_ckpt, tmp_path, tiny):
    """configs/pi05_fc_finetune.json through the real lerobot-train, on a tiny real pi05_fc."""
    from safetensors.torch import load_file

    from lerobot_flowcontrol.checkpoints.convert import convert_checkpoint
    from lerobot_flowcontrol.data.selection import base_policy_stats, write_stats
    from lerobot_flowcontrol.policies.tiny import make_tiny_dataset

    base = convert_checkpoint(pi05_ckpt, tmp_path / "pi05_fc", check=False)
    make_tiny_dataset(tmp_path / "data", episodes=2, frames=10)
    write_stats(tmp_path / "data", base_policy_stats(base))  # what select-successful --base-policy does
    cfg = Path(__file__).parents[2] / "configs" / "pi05_fc_finetune.json"
    r = subprocess.run(
        [
            str(BIN / "lerobot-train"),
            f"--config_path={cfg}",
            f"--policy.path={base}",
            "--dataset.repo_id=local/tiny_fc",
            f"--dataset.root={tmp_path / 'data'}",
            "--policy.device=cpu",
            "--policy.gradient_checkpointing=false",
            "--steps=2",
            "--batch_size=2",
            "--num_workers=0",
            "--save_freq=2",
            f"--output_dir={tmp_path / 'ft'}",
        ],
        capture_output=True,
        text=True,
        env=dict(ENV, FLOWCONTROL_TINY_PI="1"),
        cwd=tmp_path,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    ft = tmp_path / "ft" / "checkpoints" / "last" / "pretrained_model"
    cfgj = json.loads((ft / "config.json").read_text())
    assert cfgj["type"] == "pi05_fc" and cfgj["train_expert_only"] and cfgj["optimizer_lr"] == 2.5e-05
    before, after = load_file(str(base / "model.safetensors")), load_file(str(ft / "model.safetensors"))
    vlm = [k for k in before if ".paligemma_with_expert.paligemma." in k]
    expert = [k for k in before if "gemma_expert" in k or "action_" in k]
    assert vlm and expert
    assert all(torch.equal(before[k], after[k]) for k in vlm)  # frozen
    assert any(not torch.equal(before[k], after[k]) for k in expert)  # trained

    def norm(d):
        return load_file(str(next(d.glob("policy_preprocessor_step_*_normalizer_processor.safetensors"))))

    nb, na = norm(base), norm(ft)
    # LeRobot saves every dataset feature's stats; the policy's own features must keep the base's
    feats = set(cfgj["input_features"]) | set(cfgj["output_features"])
    own = [k for k in nb if k.rsplit(".", 1)[0] in feats]
    assert any(k.startswith("action.") for k in own) and set(own) <= set(na)
    assert all(torch.allclose(nb[k], na[k]) for k in own)  # steering space unchanged


@pytest.mark.slow
def test_finetune_chain_smoke(tmp_path):
    """scripts/finetune_chain.py --smoke: lerobot-eval -> record-sim (lerobot-record's record() with
    a simulated operator) -> select-successful -> fine-tune -> lerobot-eval of the fine-tuned
    checkpoint (it loads and acts). The operator-steered evaluations are left out: lerobot-eval with
    an operator key source is tested in test_eval_steering_cli.py."""
    from lerobot_flowcontrol.checkpoints import available_checkpoints

    task = "marker_bowl" if "marker_bowl" in available_checkpoints() else "two_block"
    assert task in available_checkpoints()
    script = Path(__file__).parents[2] / "scripts" / "finetune_chain.py"
    r = subprocess.run(
        [
            sys.executable,
            str(script),
            "--smoke",
            "--no-steered-evals",
            "--task",
            task,
            "--out",
            str(tmp_path / "chain"),
        ],
        capture_output=True,
        text=True,
        env=ENV,
        timeout=1200,
    )
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    s = json.loads((tmp_path / "chain" / "summary.json").read_text())
    assert s["recorded"]["episodes"] == 3 and s["selected"]["successful"] >= 1
    assert s["recorded"]["label_sources"]  # labels came from the operator's keys or the sim
    assert s["finetuned"]["episodes"] == 1  # the smoke run evaluates one episode per stage
    assert "base_steered" not in s and "finetuned_steered" not in s
    assert Path(s["finetuned_policy"], "model.safetensors").is_file()


# A scene (robot seed) and a sampling seed (teleop seed) where the shipped pi0.5, pressed left for
# its first second with the shipped steering (escalation on), places the left block: at frame 122
# (8.1 s) in `lerobot-flowcontrol record-sim` with these arguments, which gives the frames
# lerobot-record gives. 25 s leave the real-time loop room to get there on a loaded machine (it
# keeps about half its frames). A retrain, or new steering defaults, updates them.
PI05_LEFT_SEED = 400012
PI05_TELEOP_SEED = 1
PI05_EPISODE_S = 25


@pytest.mark.slow
def test_pi05_record_select_finetune_through_the_clis(tmp_path):
    """The shipped small pi0.5 through the real CLIs: lerobot-record with the keyboard teleop on it,
    a 1 s press of "left" and --robot.target=left (its cameras at the policy's size, the object
    poses and the steer.* features recorded; success only for the left block), then
    select-successful keeps the successful episode, then lerobot-train with
    configs/pi05_fc_finetune.json (train_expert_only) on it: only the action expert's weights change."""
    from safetensors.torch import load_file

    from lerobot_flowcontrol.checkpoints import checkpoint_path

    root = Path(__file__).parents[2]
    base = checkpoint_path("pi05_two_block")
    rec = tmp_path / "rec"
    r = subprocess.run(
        [
            str(BIN / "lerobot-record"),
            "--robot.type=flowcontrol_panda_sim",
            "--robot.task=two_block",
            "--robot.target=left",
            f"--robot.seed={PI05_LEFT_SEED}",
            "--robot.camera_names=[scene,wrist]",
            "--robot.image_size=32",
            "--teleop.type=flowcontrol_keyboard",
            f"--teleop.policy_path={base}",
            "--teleop.key_source=scripted:left_arrow@0-1",
            f"--teleop.seed={PI05_TELEOP_SEED}",
            "--dataset.repo_id=local/pi05_steered",
            f"--dataset.root={rec}",
            "--dataset.num_episodes=1",
            f"--dataset.episode_time_s={PI05_EPISODE_S}",
            "--dataset.reset_time_s=0",
            "--dataset.single_task=put the block in the hole",
            "--dataset.push_to_hub=false",
            "--dataset.video=false",
            "--dataset.fps=15",
            "--play_sounds=false",
            "--display_data=false",
        ],
        capture_output=True,
        text=True,
        env=dict(ENV, OMP_NUM_THREADS="1"),
        timeout=600,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    feats = json.loads((rec / "meta" / "info.json").read_text())["features"]
    assert feats["observation.images.scene"]["shape"] == [32, 32, 3]  # the policy's own camera size
    assert feats["observation.environment_state"]["shape"] == [16] and "steer.active" in feats
    assert _labels(rec) == [True], r.stderr[-2000:]  # the left block placed: a success to select
    sel = tmp_path / "sel"
    r = _select_successful(rec, sel, base)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "kept 1 of 1 episodes" in r.stdout
    ft = tmp_path / "ft"
    r = subprocess.run(
        [
            str(BIN / "lerobot-flowcontrol"),
            "train",
            f"--config_path={root / 'configs' / 'pi05_fc_finetune.json'}",
            f"--policy.path={base}",
            "--dataset.repo_id=local/pi05_successful",
            f"--dataset.root={sel}",
            f"--output_dir={ft}",
            "--steps=2",
            "--save_freq=2",
            "--batch_size=4",
            "--num_workers=0",
        ],
        capture_output=True,
        text=True,
        env=ENV,
        timeout=600,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    before = load_file(str(base / "model.safetensors"))
    after = load_file(str(ft / "checkpoints" / "last" / "pretrained_model" / "model.safetensors"))
    # LeRobot 0.7 (transformers 5.22) saves SigLIP's weights one level up (vision_tower.embeddings,
    # not vision_tower.vision_model.embeddings); the shipped checkpoint keeps the older names.
    after = {k.replace(".vision_tower.", ".vision_tower.vision_model.", 1): v for k, v in after.items()}
    assert before.keys() == after.keys()
    changed = {k for k in before if not torch.equal(before[k], after[k])}
    assert changed and all(".paligemma." not in k for k in changed), sorted(changed)[:5]  # expert only
    assert any("gemma_expert" in k for k in changed)


@pytest.mark.slow
def test_reproduce_paper_smoke(tmp_path):
    """scripts/reproduce_paper.py all --smoke: every experiment runs and writes its table and plot."""
    script = Path(__file__).parents[2] / "scripts" / "reproduce_paper.py"
    r = subprocess.run(
        [sys.executable, str(script), "all", "--smoke", "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        env=dict(ENV, OMP_NUM_THREADS="1"),
        timeout=1200,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    for name in ("fig3", "fig5", "fig6", "baselines", "table1"):
        rows = json.loads((tmp_path / f"{name}.json").read_text())["rows"]
        assert rows and all(row["episodes"] == 2 for row in rows), name
    base = json.loads((tmp_path / "baselines.json").read_text())["rows"]
    assert {r["condition"] for r in base} >= {
        "override tau=16",
        "inversion tau=16",
        "partial noising gamma=0.5 tau=16",
    }
    # conformity and latency are measured for every method
    assert all(r["sample_distance"] >= 0 and r["chunk_time_ratio"] > 0 for r in base)
    fig5 = json.loads((tmp_path / "fig5.json").read_text())["rows"]
    assert {r["condition"] for r in fig5} == {"autonomous", "operator average", "operator average, K=7"}
    table1 = json.loads((tmp_path / "table1.json").read_text())["rows"]
    assert [(r["condition"], r["K"]) for r in table1[:3]] == [
        ("autonomous", 0),
        ("operator expert", 0),
        ("operator expert, K=4", 4),
    ]
    for r in fig5:  # every episode is classified exactly once by what was placed and by what was reached
        assert sum(r[f"placed_{c}"] for c in ("correct", "off_by_one", "further", "none")) == 2
        assert sum(r[f"reached_{c}"] for c in ("correct", "off_by_one", "further", "none")) == 2
    for png in ("fig3.png", "fig4d_alignment.png", "fig5.png", "fig6.png", "fig6_k.png", "baselines.png"):
        assert (tmp_path / png).stat().st_size > 1000, png
