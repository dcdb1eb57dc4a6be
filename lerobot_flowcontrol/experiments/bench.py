"""``lerobot-flowcontrol bench``: what steering costs. Prints figures; nothing here passes or fails.

Steered and unsteered ``predict_action_chunk`` calls are interleaved in one run on the same model
and observation, so the ratio is not skewed by warm-up or machine load drift.
"""

from __future__ import annotations

import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from lerobot_flowcontrol.checkpoints import checkpoint_path
from lerobot_flowcontrol.core.config import SteeringConfig
from lerobot_flowcontrol.policies.tiny import tiny_observation, tiny_pi_models
from lerobot_flowcontrol.robots.config_flowcontrol_panda_sim import FlowControlPandaSimConfig
from lerobot_flowcontrol.robots.flowcontrol_panda_sim import FlowControlPandaSim
from lerobot_flowcontrol.sim.robots.panda import FlowControlPandaEnv
from lerobot_flowcontrol.teleoperators.config_flowcontrol_keyboard import FlowControlKeyboardConfig
from lerobot_flowcontrol.teleoperators.flowcontrol_keyboard import FlowControlKeyboard

from .rollouts import load_policy, observation_batch, run_episode
from .sim_speed import step_rates
from .tiny_pi05 import load_tiny_pi05_fc

EMBODIMENT = FlowControlPandaEnv.embodiment


def _time_calls(fn_a, fn_b, repeats: int) -> tuple[list[float], list[float]]:
    a, b = [], []
    for i in range(repeats):
        for fn, out in ((fn_a, a), (fn_b, b)) if i % 2 == 0 else ((fn_b, b), (fn_a, a)):
            t = time.perf_counter()
            fn()
            out.append(time.perf_counter() - t)
    return a, b


def steering_overhead_tiny_pi05(repeats: int = 50, device: str = "cpu", perturb_steps: int = 0) -> dict:
    with tempfile.TemporaryDirectory() as d, tiny_pi_models():
        policy, pre, _ = load_tiny_pi05_fc(Path(d), device=device)
        policy.config.steering = SteeringConfig(tau=8, perturb_steps=perturb_steps)
        obs = pre(tiny_observation())
        u = policy.action_normalizer.unnormalize(torch.full((policy.action_dim,), -1.0)).to(device)
        sync = torch.cuda.synchronize if device.startswith("cuda") else (lambda: None)

        def plain():
            policy.predict_action_chunk(obs)
            sync()

        def steered():
            policy.predict_action_chunk(obs, steer_action=u)
            sync()

        for _ in range(5):
            plain()
            steered()
        a, b = _time_calls(plain, steered, repeats)
    ma, mb = statistics.median(a), statistics.median(b)
    return {
        "model": "tiny pi05 (real PI05Policy)",
        "device": device,
        "repeats": repeats,
        "K": perturb_steps,
        "unsteered_ms": 1e3 * ma,
        "steered_ms": 1e3 * mb,
        "ratio": mb / ma,
    }


SHIPPED_MODES = (
    ("set", 0, 0.5),
    ("set", 4, 0.5),
    ("add", 0, 0.5),
    ("partial", 0, 0.5),
    ("inversion", 0, 0.5),
    ("override", 0, 0.5),
)


def steering_cost_shipped(
    repeats: int = 50, device: str = "cpu", name: str = "two_block", modes=SHIPPED_MODES
) -> list[dict]:
    """Every steering mode (flow control and the baselines) vs unsteered, on a shipped policy."""
    policy, pre, _ = load_policy(str(checkpoint_path(name)), device=device)
    env = FlowControlPandaEnv(name, obs_images=False)
    o, _ = env.reset(seed=0)
    obs = pre(observation_batch(o, env))
    u = policy.action_normalizer.unnormalize(torch.full((policy.action_dim,), 0.5)).to(device)
    rows = []
    for mode, k, gamma in modes:
        policy.config.steering = SteeringConfig(mode=mode, tau=8, perturb_steps=k, gamma=gamma)
        a, b = _time_calls(
            lambda: policy.predict_action_chunk(obs),
            lambda: policy.predict_action_chunk(obs, steer_action=u),
            repeats,
        )
        ma, mb = statistics.median(a), statistics.median(b)
        rows.append(
            {
                "model": f"smallflow_fc {name} (shipped)",
                "mode": mode,
                "K": k,
                "gamma": gamma,
                "unsteered_ms": 1e3 * ma,
                "steered_ms": 1e3 * mb,
                "ratio": mb / ma,
            }
        )
    return rows


def escalation_cost(
    episodes: int = 6, repeats: int = 30, device: str = "cpu", name: str = "two_block", onset_s: float = 2.0
) -> list[dict]:
    """What each escalation level costs, on a shipped policy: closed-loop episodes with "left"
    pressed late (from ``onset_s``, held until the arm is near the left block), every fresh chunk's
    distance to the nearest of 8 of the policy's own samples (the baselines table's measure) by the
    K its level gave it, and the steered / unsteered chunk-time ratio at that K (interleaved calls)."""
    from collections import defaultdict

    from .rollouts import press_left_until_near_left_block

    policy, pre, post = load_policy(str(checkpoint_path(name)), device=device)
    policy.config.steering.tau = 16
    env = FlowControlPandaEnv(name, obs_images=False)
    by_k: dict[int, list[float]] = defaultdict(list)
    unsteered: list[float] = []
    for i in range(episodes):
        res = run_episode(
            policy,
            pre,
            post,
            env,
            900000 + i,
            operator=press_left_until_near_left_block(start_s=onset_s),
            sample_distance=8,
        )
        for steered, d, k in res.sample_distance:
            (by_k[k] if steered else unsteered).append(d)
    o, _ = env.reset(seed=0)
    obs = pre(observation_batch(o, env))
    u = policy.action_normalizer.unnormalize(torch.full((policy.action_dim,), 0.5)).to(device)
    esc = policy.config.steering.escalation
    rows = [
        {
            "K": None,
            "level": None,
            "chunks": len(unsteered),
            "distance": float(np.mean(unsteered or [np.nan])),
        }
    ]
    for level in [i / esc.levels for i in range(esc.levels + 1)]:
        policy.set_steering(u, level=level)
        try:
            a, b = _time_calls(
                lambda: policy.sample_unsteered(obs), lambda: policy.predict_action_chunk(obs), repeats
            )
        finally:
            policy.clear_steering()
        k = policy.steering_state.last_perturb_steps  # what the policy used (none for a position policy)
        d = by_k.get(k, [])
        rows.append(
            {
                "K": k,
                "level": level,
                "speed_scale": esc.speed_scale_at(level),
                "chunks": len(d),
                "distance": float(np.mean(d)) if d else float("nan"),
                "ratio": statistics.median(b) / statistics.median(a),
            }
        )
    return rows


def ik_solve_time(repeats: int = 500) -> float:
    """Median time of one damped-least-squares IK solve (keyboard command -> joint velocities), ms."""
    kin = EMBODIMENT.kinematics()
    home = np.asarray(EMBODIMENT.home)
    twist = np.array([0.0, 0.1, 0.0, 0.0, 0.0, 0.0])
    times = []
    for i in range(repeats):
        q = home + 0.01 * np.sin(np.arange(EMBODIMENT.n_joints) + i)
        t = time.perf_counter()
        kin.joint_velocities(q, twist, position_only=True)
        times.append(time.perf_counter() - t)
    return 1e3 * statistics.median(times)


def key_press_latency(trials: int = 20, device: str = "cpu", name: str = "two_block", seed: int = 0) -> dict:
    """Wall time from a key press to the first action of a steered chunk leaving for the robot.

    The loop is ``lerobot-record``'s: the simulated robot and our teleop at the embodiment's rate (observation ->
    teleop action -> send, then sleep to the next tick). A second thread presses the key at a random
    moment, as the desktop listener does; the latency is the wait for the next tick plus one steered
    chunk. ``trials`` presses, each held until its steered action has been sent, then released.
    """
    import threading

    hz = EMBODIMENT.control_hz

    robot = FlowControlPandaSim(
        FlowControlPandaSimConfig(task=name, camera_names=[], seed=seed, hold_after_end_s=0.0)
    )
    teleop = FlowControlKeyboard(
        FlowControlKeyboardConfig(
            policy_path=str(checkpoint_path(name)), key_source="scripted:", device=device, seed=seed
        )
    )
    robot.connect()
    teleop.connect()
    keys = teleop.keyboard.keys
    rng = np.random.default_rng(seed)
    period = 1.0 / hz
    latencies, waits = [], []
    pressed: dict = {}

    def press():
        pressed["t"] = time.perf_counter()
        keys.press("left_arrow")

    try:
        for _ in range(trials):
            pressed.clear()
            timer = threading.Timer(rng.uniform(0.3, 0.3 + period), press)
            timer.start()
            next_tick = time.perf_counter()
            for _tick in range(int(2 * hz)):
                tick_start = time.perf_counter()
                robot.get_observation()
                robot.send_action(teleop.get_action())
                sent = time.perf_counter()
                if "t" in pressed and teleop.keyboard.last_keys.active:
                    latencies.append(sent - pressed["t"])
                    waits.append(max(0.0, tick_start - pressed["t"]))
                    break
                next_tick += period
                time.sleep(max(0.0, next_tick - time.perf_counter()))
            timer.join()
            keys.release("left_arrow")
            for _tick in range(4):  # a few unsteered ticks before the next press
                robot.get_observation()
                robot.send_action(teleop.get_action())
                time.sleep(period)
    finally:
        teleop.disconnect()
        robot.disconnect()
    ms = 1e3 * np.asarray(latencies)
    return {
        "trials": len(latencies),
        "mean_ms": float(ms.mean()),
        "median_ms": float(np.median(ms)),
        "p95_ms": float(np.percentile(ms, 95)),
        "max_ms": float(ms.max()),
        "mean_wait_for_tick_ms": 1e3 * float(np.mean(waits)),
        "tick_ms": 1e3 * period,
    }


def browser_key_latency(
    presses: int = 20, device: str = "cpu", seed: int = 0, fps_window_s: float = 5.0
) -> dict:
    """``lerobot-flowcontrol play`` in real time, driven by headless Chromium: the page's key-down
    (its clock) to the first steered action sent (the control loop's), through the page, the
    socket and the loop; and the camera frames per second the page shows. The goal: one control
    period + one chunk's inference time + 20 ms."""
    import shutil
    import threading

    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.by import By
    from selenium.webdriver.common.keys import Keys

    from .play import PlayConfig, PlaySession

    session = PlaySession(PlayConfig(port=0, seed=seed, next_episode_s=0.2, device=device))
    session.page.start()
    stop = threading.Event()
    loop = threading.Thread(target=session.run, kwargs={"should_stop": stop.is_set}, daemon=True)
    loop.start()
    opts = webdriver.ChromeOptions()
    for arg in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage"):
        opts.add_argument(arg)
    driver = webdriver.Chrome(service=Service(shutil.which("chromedriver")), options=opts)
    rng = np.random.default_rng(seed)
    try:
        driver.get(session.page.url)
        shown = lambda: int(driver.find_element(By.ID, "frames-shown").text or 0)  # noqa: E731
        t0 = time.monotonic()
        while shown() < 2 and time.monotonic() - t0 < 30:
            time.sleep(0.05)
        n0, t0 = shown(), time.monotonic()
        time.sleep(fps_window_s)
        cameras = max(1, len(session.env.cameras))
        fps = (shown() - n0) / cameras / (time.monotonic() - t0)
        for _ in range(presses):
            ActionChains(driver).send_keys("r").perform()  # a fresh episode: the arm is free to move
            time.sleep(rng.uniform(0.3, 0.3 + 1.0 / session.env.control_hz))
            before = len(session.stats.latencies_ms)
            ActionChains(driver).key_down(Keys.ARROW_LEFT).perform()
            t = time.monotonic()
            while len(session.stats.latencies_ms) == before and time.monotonic() - t < 3:
                time.sleep(0.005)
            ActionChains(driver).key_up(Keys.ARROW_LEFT).perform()
            time.sleep(0.3)
    finally:
        driver.quit()
        stop.set()
        loop.join(30)
        session.close()
    policy = session.policy
    obs = session.pre(observation_batch(session._obs, session.env))
    chunk = []
    for _ in range(30):
        t = time.perf_counter()
        policy.predict_action_chunk(obs)
        chunk.append(time.perf_counter() - t)
    ms = np.asarray(session.stats.latencies_ms)
    chunk_ms = 1e3 * float(np.median(chunk))
    period_ms = 1e3 / session.env.control_hz
    return {
        "presses": len(ms),
        "mean_ms": float(ms.mean()) if len(ms) else float("nan"),
        "p95_ms": float(np.percentile(ms, 95)) if len(ms) else float("nan"),
        "goal_ms": period_ms + chunk_ms + 20.0,
        "chunk_ms": chunk_ms,
        "tick_ms": period_ms,
        "page_fps": fps,
    }


def eval_episodes_per_minute(
    episodes: int = 5, device: str = "cpu", name: str = "two_block", seed: int = 900000
) -> dict:
    """Autonomous closed-loop episodes of a shipped policy per wall-clock minute (no cameras)."""

    policy, pre, post = load_policy(str(checkpoint_path(name)), device=device)
    env = FlowControlPandaEnv(name, obs_images=False)
    t = time.perf_counter()
    sim_s = 0.0
    for i in range(episodes):
        sim_s += run_episode(policy, pre, post, env, seed + i).seconds
    wall = time.perf_counter() - t
    env.close()
    return {"episodes": episodes, "episodes_per_min": 60 * episodes / wall, "x_realtime": sim_s / wall}


def main(
    repeats: int = 50,
    device: str = "cpu",
    presses: int = 20,
    eval_episodes: int = 5,
    browser_presses: int = 20,
    escalation_episodes: int = 6,
) -> None:
    print("Steering overhead: median predict_action_chunk time, interleaved calls, same model and input")
    for k in (0, 4):
        r = steering_overhead_tiny_pi05(repeats, device, perturb_steps=k)
        print(
            f"  {r['model']} on {r['device']}, K={k}: unsteered {r['unsteered_ms']:.2f} ms, "
            f"steered {r['steered_ms']:.2f} ms, ratio {r['ratio']:.3f} ({r['repeats']} calls each)"
        )
    try:
        rows = steering_cost_shipped(repeats, device)
    except FileNotFoundError as e:
        print(f"  (shipped policy skipped: {e})")
        rows = []
    for r in rows:
        print(
            f"  {r['model']}, mode={r['mode']} K={r['K']}: unsteered {r['unsteered_ms']:.2f} ms, "
            f"steered {r['steered_ms']:.2f} ms, ratio {r['ratio']:.3f}"
        )
    if escalation_episodes:
        rows = escalation_cost(episodes=escalation_episodes, repeats=repeats, device=device)
        base = rows[0]
        print(
            f"Escalation (shipped two_block, left pressed from 2 s, {escalation_episodes} episodes): unsteered "
            f"chunks' distance to the policy's own samples {base['distance']:.3f} ({base['chunks']} chunks)"
        )
        for r in rows[1:]:
            print(
                f"  level {r['level']:.2f} (K={r['K']}, key speed x{r['speed_scale']:.2f}): distance "
                f"{r['distance']:.3f} over {r['chunks']} chunks, chunk time ratio {r['ratio']:.3f}"
            )
    print(f"IK solve (Pinocchio DLS, {EMBODIMENT.n_joints} joints): {ik_solve_time():.3f} ms median")

    rates = step_rates()
    rates.pop("substeps")
    for label, r in rates.items():
        print(
            f"Env step ({label}): {r['ms_per_control_step']:.2f} ms per {EMBODIMENT.control_hz} Hz step, {r['x_realtime']:.1f}x real time"
        )
    try:
        lat = key_press_latency(trials=presses, device=device)
        print(
            f"Key press -> first steered action sent (teleop + sim robot at {EMBODIMENT.control_hz} Hz, {lat['trials']} presses): "
            f"mean {lat['mean_ms']:.1f} ms, median {lat['median_ms']:.1f}, p95 {lat['p95_ms']:.1f}, max "
            f"{lat['max_ms']:.1f} (of which waiting for the next {lat['tick_ms']:.1f} ms tick: mean "
            f"{lat['mean_wait_for_tick_ms']:.1f})"
        )
        import importlib.util
        import shutil

        browser_ok = (
            shutil.which("chromium") and shutil.which("chromedriver") and importlib.util.find_spec("selenium")
        )
        if browser_presses and not browser_ok:
            print(
                "Browser key-down latency: skipped (needs selenium, Debian's chromium and chromium-driver; "
                "pass --browser-presses 0 to leave it out)"
            )
        elif browser_presses:
            b = browser_key_latency(presses=browser_presses, device=device)
            print(
                f"Browser key-down -> first steered action sent (lerobot-flowcontrol play, headless Chromium, "
                f"{b['presses']} presses): mean {b['mean_ms']:.1f} ms, p95 {b['p95_ms']:.1f}; goal <= "
                f"{b['goal_ms']:.1f} ms (one {b['tick_ms']:.1f} ms tick + one {b['chunk_ms']:.1f} ms chunk + 20 ms); "
                f"the page shows {b['page_fps']:.1f} camera frames per second"
            )
        ev = eval_episodes_per_minute(episodes=eval_episodes, device=device)
        print(
            f"Evaluation (shipped two_block policy, autonomous, no cameras): {ev['episodes_per_min']:.1f} episodes/min "
            f"({ev['x_realtime']:.1f}x real time, {ev['episodes']} episodes)"
        )
    except FileNotFoundError as e:
        print(f"  (shipped policy skipped: {e})")
