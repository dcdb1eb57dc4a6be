"""The live steering page in a real browser (headless Chromium through selenium): ``lerobot-flowcontrol
play`` in step-locked mode (one control tick per policy step, whatever the wall clock), outcomes
asserted in simulation time; the browser key source for real robots; the token, one controller,
and keys released when the tab closes."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

BIN = Path(sys.executable).parent
SEED = 100000  # the shipped two_block policy alone takes the right block here (checked below)


def _chrome(system_programs):
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    found = system_programs(chromium="chromium", chromedriver="chromium-driver")
    chromium, driver = found["chromium"], found["chromedriver"]
    opts = webdriver.ChromeOptions()
    opts.binary_location = chromium
    for arg in (
        "--headless=new",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-dev-shm-usage",
        "--window-size=1200,900",
    ):
        opts.add_argument(arg)
    return webdriver.Chrome(service=Service(driver), options=opts)


@pytest.fixture(scope="module")
def browser(system_programs):
    d = _chrome(system_programs)
    yield d
    d.quit()


def _wait(cond, timeout=60.0, what="condition"):
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        v = cond()
        if v:
            return v
        time.sleep(0.02)
    raise AssertionError(f"timed out after {timeout:.0f} s waiting for {what}")


def _text(d, element_id):
    from selenium.webdriver.common.by import By

    return d.find_element(By.ID, element_id).text


def _data(d, name):
    from selenium.webdriver.common.by import By

    return d.find_element(By.TAG_NAME, "body").get_attribute(f"data-{name}")


def _frames(d) -> int:
    return int(_text(d, "frames-shown") or 0)


def _printed_url(proc, pattern: str, timeout: float = 120.0) -> str:
    """The URL a CLI prints (``pattern``'s group 1) once it serves its page; fails with its output."""
    lines = []
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        line = proc.stdout.readline()
        if not line:
            break
        lines.append(line)
        m = re.search(pattern, line)
        if m:
            return m.group(1)
    raise AssertionError("no URL printed:\n" + "".join(lines[-30:]))


def test_holding_arrow_left_steers_the_autonomous_right_choice_to_the_left_block(browser, cli_env):
    """Through the real CLI: the page shows frames; ArrowLeft held by real key events moves the TCP
    toward +y and the left block is reached on a seed where the policy alone goes right; after the
    release nothing is steered any more."""
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.keys import Keys

    from lerobot_flowcontrol.checkpoints import checkpoint_path
    from lerobot_flowcontrol.experiments.rollouts import load_policy, run_episode
    from lerobot_flowcontrol.sim.robots.panda import FlowControlPandaEnv

    alone = run_episode(
        *load_policy(str(checkpoint_path("two_block"))),
        FlowControlPandaEnv("two_block", obs_images=False),
        SEED,
    )
    assert alone.reached == "block_right"

    cmd = [str(BIN / "lerobot-flowcontrol"), "play", "--step-locked", "--start-paused", "--port", "0"]
    cmd += ["--seed", str(SEED), "--image-size", "96", "--next-episode-s", "0"]
    proc = subprocess.Popen(cmd, env=cli_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        url = _printed_url(proc, r"open (http://\S+) to steer")
        browser.get(url)
        _wait(lambda: _frames(browser) >= 2, what="camera frames on the page")
        assert "you control" in _text(browser, "role")
        y0 = float(_wait(lambda: _data(browser, "tcp-y"), what="the status"))
        ActionChains(browser).key_down(Keys.ARROW_LEFT).perform()
        _wait(lambda: "left_arrow" in _text(browser, "held"), what="the held key on the page")
        ActionChains(browser).send_keys(Keys.SPACE).perform()  # go on (it started paused)
        # Two seconds of simulation time (30 control ticks) held, as a person who wants the other
        # block would press (escalation takes a shorter tap for a correction and pushes it less).
        _wait(lambda: int(_data(browser, "step") or 0) >= 30, what="30 control ticks")
        # The escalation level is shown live (0 while the arm follows the key, up to 1 while it does not).
        assert 0.0 <= float(_data(browser, "level")) <= 1.0
        assert _text(browser, "level-text") != ""
        ActionChains(browser).key_up(Keys.ARROW_LEFT).perform()
        released_at = int(_data(browser, "step"))
        y_release = float(_data(browser, "tcp-y"))
        _wait(lambda: _text(browser, "held") == "-", what="the release on the page")
        steered = int(_data(browser, "steered"))
        _wait(lambda: int(_data(browser, "step")) >= released_at + 15, what="15 more ticks")
        assert int(_data(browser, "steered")) <= steered + 1  # the tick in flight at the release
        assert y_release > y0 + 0.05, (y0, y_release)  # 0.1 m/s toward +y for ~2 s
        _wait(lambda: _data(browser, "reached"), timeout=120, what="a block reached")
        assert _data(browser, "reached") == "left"
        _wait(lambda: _text(browser, "result") != "running", timeout=180, what="the episode's end")
        assert "left 1" in _text(browser, "counts-steered")
        browser.save_screenshot(
            str(Path(os.environ.get("FLOWCONTROL_SCREENSHOT_DIR", "/tmp")) / "play_page.png")
        )
    finally:
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=60)
    assert proc.returncode == 0, out[-3000:]
    assert "chosen with steering: {'left': 1}" in out


def test_closing_the_tab_releases_the_keys_and_a_second_page_is_read_only(browser):
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.keys import Keys

    from lerobot_flowcontrol.web.server import SteeringPage

    with SteeringPage("127.0.0.1", 0) as page:
        page.publish({"episode": 0})
        main = browser.current_window_handle
        browser.switch_to.new_window("tab")
        first = browser.current_window_handle
        browser.get(page.url)
        _wait(lambda: "you control" in _text(browser, "role"), what="the first page in control")
        ActionChains(browser).key_down(Keys.ARROW_LEFT).perform()
        _wait(lambda: page.held_keys() == {"left_arrow"}, what="the key held")
        browser.close()  # the tab goes with the key still down
        _wait(lambda: page.held_keys() == set(), timeout=2.0, what="the keys released")
        browser.switch_to.window(main)

        # Two pages: the first controls, the second says it is read-only and its keys do nothing.
        browser.get(page.url)
        _wait(lambda: "you control" in _text(browser, "role"), what="control")
        browser.switch_to.new_window("tab")
        browser.get(page.url)
        _wait(lambda: "read-only" in _text(browser, "role"), what="the second page read-only")
        ActionChains(browser).key_down(Keys.ARROW_LEFT).perform()
        time.sleep(0.3)
        assert page.held_keys() == set()
        ActionChains(browser).key_up(Keys.ARROW_LEFT).perform()
        browser.close()
        browser.switch_to.window(main)
        del first


def test_the_token_is_enforced_off_127_0_0_1(browser):
    from lerobot_flowcontrol.web.server import SteeringPage

    with SteeringPage("127.0.0.2", 0) as page:
        img = np.full((32, 32, 3), 200, np.uint8)
        # The status itself is test_web_server's; here, what the browser shows. Chromium may hand
        # back the plain-text error document before its body is in the DOM.
        browser.get(f"http://127.0.0.2:{page.port}/")
        _wait(lambda: "403" in browser.page_source and "token" in browser.page_source, 10, "the 403 page")
        browser.get(page.url)
        _wait(lambda: "you control" in _text(browser, "role"), what="the page with its token")
        for _ in range(50):
            page.publish({"episode": 0}, {"scene": img})
            if _frames(browser) >= 1:
                break
            time.sleep(0.1)
        assert _frames(browser) >= 1


def test_the_browser_key_source_shows_the_robots_cameras_and_feeds_the_keyboard_path(browser):
    """``--policy.key_source=browser:PORT``: the page shows the robot's camera images from the
    observation bus, its keys become the user action through the same path as every key source, and
    y marks success; r / space are no commands there."""
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.keys import Keys

    from lerobot_flowcontrol.embodiment import PANDA
    from lerobot_flowcontrol.plugin import register
    from lerobot_flowcontrol.teleop import KeyboardPolicySource, KeyboardSteering
    from lerobot_flowcontrol.teleop.bus import BUS
    from lerobot_flowcontrol.teleop.keys import make_key_source
    from lerobot_flowcontrol.web.key_source import BrowserKeySource

    register()
    keys = make_key_source("browser:0", fps=PANDA.control_hz)
    assert isinstance(keys, BrowserKeySource)
    source = KeyboardPolicySource(keys, KeyboardSteering(PANDA), horizon=8)  # starts the page
    BUS.clear()
    try:
        obs = {n: float(v) for n, v in zip(PANDA.state_names, [*PANDA.home, 0.0], strict=True)}
        obs["wrist"] = np.full((48, 48, 3), 90, np.uint8)
        BUS.publish(obs, q=np.asarray(PANDA.home), gripper=0.0, embodiment="panda")
        browser.get(keys.page.url)
        _wait(lambda: "you control" in _text(browser, "role"), what="control")
        assert not browser.find_element("id", "settings").is_displayed()  # play-only controls hidden
        _wait(
            lambda: keys.poll() is not None and _frames(browser) >= 1, what="the robot's camera on the page"
        )
        ActionChains(browser).key_down(Keys.ARROW_LEFT).perform()
        _wait(lambda: keys.page.held_keys() == {"left_arrow"}, what="the key")
        inp = source(obs)  # the policy's poll: read the keys, then the user action
        assert inp is not None and inp.cartesian[1] > 0 and inp.dims == list(PANDA.arm_dims)
        ActionChains(browser).key_up(Keys.ARROW_LEFT).send_keys("r").send_keys(Keys.SPACE).perform()
        ActionChains(browser).key_down("y").perform()
        _wait(lambda: keys.poll().mark is True, what="the success mark")
        ActionChains(browser).key_up("y").perform()
        assert keys.page.take_commands() == []
    finally:
        source.stop()
        BUS.clear()


def test_lerobot_rollout_steered_from_the_page_records_the_keys(browser, cli_env, tmp_path, free_port):
    """``lerobot-rollout --policy.key_source=browser:PORT`` on the simulated Panda: the page shows the
    robot's camera, the key held on it reaches the policy, and the episodic recording carries it
    in ``steer.*``."""
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.keys import Keys

    from lerobot_flowcontrol.checkpoints import checkpoint_path

    port, root = free_port(), tmp_path / "rollout_browser"
    cmd = [
        str(BIN / "lerobot-rollout"),
        f"--policy.path={checkpoint_path('two_block')}",
        "--robot.type=flowcontrol_panda_sim",
        "--robot.task=two_block",
        "--robot.camera_names=[scene]",
        "--robot.image_size=64",
        "--fps=15",
        "--strategy.type=episodic",
        "--inference.type=sync",
        "--dataset.repo_id=local/rollout_browser",
        f"--dataset.root={root}",
        "--dataset.num_episodes=1",
        "--dataset.fps=15",  # LeRobot 0.7 checks it against --fps; its default is 30
        "--dataset.episode_time_s=8",
        "--dataset.reset_time_s=0.5",
        "--dataset.single_task=put the block in the hole",
        "--dataset.push_to_hub=false",
        "--dataset.video=false",  # PNG frames: no encoder competing for the 2 cores
        f"--policy.key_source=browser:{port}",
    ]
    proc = subprocess.Popen(
        cmd, env=cli_env(), cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
    )
    try:
        url = _printed_url(proc, r"steer from (http://\S+)")
        assert url == f"http://127.0.0.1:{port}/"
        browser.get(url)
        _wait(lambda: _frames(browser) >= 1, what="the robot's camera on the page")
        assert _text(browser, "cameras").strip() == "scene"
        ActionChains(browser).key_down(Keys.ARROW_LEFT).perform()
        _wait(lambda: "left_arrow" in _text(browser, "held"), what="the key held")
        # Held for at least 8 control steps (the page shows one frame per step at most), however
        # slowly a loaded machine runs them, and at least 1.5 s.
        shown, t_held = _frames(browser), time.monotonic()
        _wait(lambda: _frames(browser) >= shown + 8 and time.monotonic() - t_held >= 1.5, what="8 steps held")
        ActionChains(browser).key_up(Keys.ARROW_LEFT).perform()
        out, _ = proc.communicate(timeout=240)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, (out or "")[-3000:]
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    ds = LeRobotDataset("local/rollout_browser", root=root, video_backend="pyav")
    active = [bool(ds[i]["steer.active"]) for i in range(ds.num_frames)]
    steered = [i for i in range(ds.num_frames) if active[i]]
    assert 5 <= len(steered) < ds.num_frames
    # The key's +y at 0.1 m/s, times the escalation's speed scale at the level recorded with it.
    from lerobot_flowcontrol.core.config import EscalationConfig

    esc = json.loads((checkpoint_path("two_block") / "config.json").read_text())["steering"]["escalation"]
    esc = EscalationConfig(**esc)
    for i in steered:
        c, level = ds[i]["steer.cartesian"].numpy(), float(ds[i]["steer.level"])
        assert abs(c[1] - 0.1 * esc.speed_scale_at(level)) < 1e-5 and c[0] == 0 and c[2] == 0, (i, c, level)


def test_the_steering_settings_change_on_the_page(browser):
    """tau, K, mode, key speed and the key frame set on the page reach the policy and the keyboard
    path; with keys relative to the scene camera's view, "forward" is away from the camera."""
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import Select

    from lerobot_flowcontrol.experiments.play import PlayConfig, PlaySession
    from lerobot_flowcontrol.teleop.keymaps import KeyState

    session = PlaySession(PlayConfig(port=0, image_size=64, start_paused=True))
    session.page.start()
    try:
        session.new_episode()
        session.tick()
        browser.get(session.page.url)
        _wait(lambda: "you control" in _text(browser, "role"), what="control")

        def set_number(element_id, value):
            el = browser.find_element(By.ID, element_id)
            el.clear()
            el.send_keys(str(value))
            browser.find_element(By.ID, "held").click()  # focus leaves the field: its change event

        set_number("tau", 12)
        set_number("perturb_steps", 3)
        Select(browser.find_element(By.ID, "mode")).select_by_visible_text("add")
        Select(browser.find_element(By.ID, "key_frame")).select_by_value("camera")
        browser.execute_script(
            "const el = document.getElementById('speed'); el.value = 0.15;"
            "el.dispatchEvent(new Event('change'));"
        )

        def applied():
            session.tick()  # paused: applies the page's commands, advances nothing
            st = session.policy.config.steering
            return (
                st.tau == 12
                and st.perturb_steps == 3
                and st.mode == "add"
                and session.key_frame == "camera"
                and abs(session.steering.speed - 0.15) < 1e-9
            )

        _wait(applied, timeout=10, what="the settings applied")
        yaw = session.scene_camera_yaw()
        assert session.steering.view_yaw == yaw and session.episode.step == 0
        v = session.steering.cartesian_velocity(KeyState(frozenset({"forward"})))
        cam = session.env.model.camera(session.env.scene_camera).id
        look = -session.env.data.cam_xmat[cam].reshape(3, 3)[:, 2]
        assert v[:2] @ look[:2] > 0.95 * np.linalg.norm(v[:2]) * np.linalg.norm(look[:2])
        # Out-of-range values are refused with a log line; the settings stay.
        session.page._commands.append({"command": "settings", "tau": 999, "speed": -1})
        session.page._commands.append({"command": "settings", "perturb_steps": float("inf")})
        session.tick()
        st = session.policy.config.steering
        assert st.tau == 12 and st.perturb_steps == 3 and abs(session.steering.speed - 0.15) < 1e-9
    finally:
        session.close()
