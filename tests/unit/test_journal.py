"""The episode journal follows lerobot-record's log lines: it writes an episode once meta/info.json
counts it saved, drops a re-recorded one, keeps nothing of the reset phase, and a dataset with a
journal left by a crash is refused until it is recovered."""

from __future__ import annotations

import json
import logging
import sys

import numpy as np
import pytest

from lerobot_flowcontrol.data import journal as journal_mod
from lerobot_flowcontrol.data.journal import UnrecoveredCrashError, journal_for, read_journal
from lerobot_flowcontrol.data.recover import recover
from lerobot_flowcontrol.data.steer_log import JOURNAL_DIR

log = logging.getLogger("lerobot.record")  # stands for lerobot-record's log_say


@pytest.fixture
def recording(tmp_path, monkeypatch, caplog):
    caplog.set_level(logging.INFO)
    root = tmp_path / "ds"
    (root / "meta").mkdir(parents=True)
    monkeypatch.setattr(
        sys,
        "argv",
        ["lerobot-record", f"--dataset.root={root}", "--dataset.single_task=stack", "--dataset.fps=15"],
    )
    monkeypatch.setattr(journal_mod, "_JOURNALS", {})
    yield root
    for _, j in list(journal_mod._JOURNALS.values()):
        j.close()


def _saved(root, n):
    (root / "meta" / "info.json").write_text(json.dumps({"total_episodes": n}))


def _ticks(journal, n, start=0.0):
    for i in range(n):
        journal.observe({"j1.pos": start + i, "j2.pos": -(start + i), "cam": np.zeros((2, 2, 3))})
        journal.act({"j1.vel": 10 * (start + i), "j2.vel": 1.0})


def test_the_journal_writes_saved_episodes_and_drops_discarded_ones(recording):
    root = recording
    _saved(root, 0)
    journal = journal_for(object())
    assert journal_for(object()) is None  # a second robot (inside a tap) does not journal
    log.info("Recording episode 0")
    _ticks(journal, 3)
    log.info("Reset the environment")
    _ticks(journal, 5, start=100)  # not recorded
    _saved(root, 1)
    log.info("Recording episode 1")
    _ticks(journal, 2, start=200)
    log.info("Reset the environment")
    log.info("Recording episode 1")  # re-recorded: lerobot-record saved nothing
    _ticks(journal, 4, start=300)
    _saved(root, 2)
    log.info("Stop recording")
    episodes = read_journal(root)
    assert sorted(episodes) == [0, 1]
    assert episodes[0]["state"].tolist() == [[0, 0], [1, -1], [2, -2]]
    assert episodes[0]["state_names"] == ["j1.pos", "j2.pos"]
    assert episodes[0]["action"][:, 0].tolist() == [0, 10, 20]
    assert episodes[1]["state"][:, 0].tolist() == [300, 301, 302, 303]
    assert episodes[1]["task"] == "stack"
    assert [w[:2] for w in journal.written] == [(0, 3), (1, 4)]


def test_an_unsaved_episode_in_progress_is_not_journalled(recording):
    root = recording
    _saved(root, 0)
    journal = journal_for(object())
    log.info("Recording episode 0")
    _ticks(journal, 3)
    log.info("Stop recording")  # Ctrl-C mid-episode: lerobot-record saves nothing
    assert read_journal(root) == {}


def test_a_crashed_dataset_is_refused_until_recovered(recording):
    root = recording
    (root / JOURNAL_DIR).mkdir()
    with pytest.raises(UnrecoveredCrashError, match=f"lerobot-flowcontrol recover {root}"):
        journal_for(object())


def test_recover_changes_nothing_when_a_saved_episode_is_in_neither_place(tmp_path):
    root = tmp_path / "ds"
    (root / "meta").mkdir(parents=True)
    info = {
        "fps": 15,
        "total_episodes": 2,
        "total_frames": 4,
        "data_path": "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet",
        "features": {"action": {"dtype": "float32", "shape": [2], "names": ["a", "b"]}},
    }
    (root / "meta" / "info.json").write_text(json.dumps(info))
    with pytest.raises(Exception, match="no crash journal"):
        recover(root)
    (root / JOURNAL_DIR).mkdir()
    (root / JOURNAL_DIR / "episode-000000.json").write_text(
        json.dumps({"format": 1, "episode_index": 0, "state": [], "action": []})
    )
    with pytest.raises(Exception, match=r"episodes \[1\] of the 2 saved .*nothing was changed"):
        recover(root)
    assert sorted(p.name for p in root.iterdir()) == ["meta"]
