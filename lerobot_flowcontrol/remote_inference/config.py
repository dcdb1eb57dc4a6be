"""A ``lerobot-policy-server`` config file (``ServerConfig`` as JSON) for a flow-control checkpoint:
its features declared from the checkpoint and its embodiment, as the server requires them."""

from __future__ import annotations

import json
from pathlib import Path

from lerobot_flowcontrol.embodiment import get_embodiment
from lerobot_flowcontrol.policies.common import policy_action_space_for

#: The deployment name ``policy-server --policy.path`` serves (``--inference.deployment`` on the robot side).
DEFAULT_DEPLOYMENT = "flowcontrol"


def server_config(
    checkpoint: str | Path,
    *,
    deployment: str = DEFAULT_DEPLOYMENT,
    listen: str = "tcp/127.0.0.1:7447",
    device: str | None = None,
    robot_type: str = "flowcontrol_tap",
) -> dict:
    """The ``ServerConfig`` of ``checkpoint``: the policy's own features, named for its embodiment.

    The semantics string is ``flowcontrol/<embodiment>/<action space>``; the robot side passes the
    same to ``--inference.semantics``. ``device``: the GPU when there is one, else the CPU
    (``--model.device``). ``listen``: loopback unless given (``--zenoh.listen_endpoints``), so
    nothing is served to the network by default.
    """
    import torch
    from lerobot.configs import PreTrainedConfig

    device = device or ("cuda" if torch.cuda.is_available() else "cpu")

    cfg = PreTrainedConfig.from_pretrained(checkpoint)
    emb = get_embodiment(getattr(cfg, "embodiment", None) or "panda")
    # The action space the policy acts (and is steered) in, as the keyboard path finds it.
    space = policy_action_space_for(emb, cfg)
    action_names = emb.action_names(space)
    semantics = f"flowcontrol/{emb.name}/{space}"
    features = []
    for name, feature in cfg.input_features.items():
        shape = list(feature.shape)
        if feature.type.name == "VISUAL":
            features.append(
                {"name": name, "shape": [shape[1], shape[2], shape[0]], "dtype": "uint8", "kind": "rgb"}
            )
        elif name == "observation.state":
            features.append({"name": name, "shape": shape, "dtype": "float32", "names": emb.state_names})
        else:
            features.append({"name": name, "shape": shape, "dtype": "float32"})
    for f in features:
        f["semantics"] = semantics
    return {
        "deployment": deployment,
        "model": {"repo_or_path": str(checkpoint), "device": device, "tf32": None},
        "execution": {"supported_modes": ["chunk"], "action_fps": emb.control_hz},
        "zenoh": {"listen_endpoints": [listen]},
        "semantics": semantics,
        "robot_type": robot_type,
        "features": features,
        "action_feature": {
            "name": "action",
            "shape": [len(action_names)],
            "dtype": "float32",
            "names": action_names,
            "semantics": semantics,
        },
    }


def write_server_config(checkpoint: str | Path, path: str | Path, **kwargs) -> Path:
    """:func:`server_config` written to ``path`` (for ``--config_path``)."""
    path = Path(path)
    path.write_text(json.dumps(server_config(checkpoint, **kwargs), indent=2))
    return path
