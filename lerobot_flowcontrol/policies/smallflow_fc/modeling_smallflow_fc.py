"""The small flow-matching policy: a transformer action expert with adaLN time conditioning."""

from __future__ import annotations

import logging
import math
from collections import deque

import torch
import torch.nn.functional as F  # noqa: N812
from lerobot.policies.chunk import ChunkPolicySpec, ExecutionMode
from lerobot.policies.common.flow_matching import euler_integrate, sample_noise, sample_time_beta
from lerobot.policies.pretrained import PreTrainedPolicy
from lerobot.policies.rtc.modeling_rtc import RTCProcessor
from torch import Tensor, nn

from lerobot_flowcontrol.core.errors import InvalidInputError, MissingInputError

from ..common import nearest_dim, object_offsets_dim, relative_dim
from ..steerable import FlowSteeringMixin
from .configuration_smallflow_fc import OBS_NEAREST, OBS_OFFSETS, OBS_RELATIVE, OBS_TCP, SmallFlowFCConfig

logger = logging.getLogger(__name__)

OBS_KEYS = ("observation.state", "observation.environment_state")
# The last executed (normalised) actions, and which of them do not exist yet (episode start).
PAST = "action_history"
PAST_PAD = "action_history_is_pad"


def _time_embedding(t: Tensor, dim: int) -> Tensor:
    half = dim // 2
    freqs = torch.exp(-math.log(1000.0) * torch.arange(half, device=t.device, dtype=torch.float32) / half)
    ang = 100.0 * t.float()[:, None] * freqs[None]  # t in [0, 1]: periods from 0.06 to 60
    return torch.cat([torch.sin(ang), torch.cos(ang)], dim=-1)


class Block(nn.Module):
    def __init__(self, width: int, heads: int, mlp_ratio: int, dropout: float):
        super().__init__()
        self.norm1 = nn.LayerNorm(width, elementwise_affine=False)
        self.attn = nn.MultiheadAttention(width, heads, dropout=dropout, batch_first=True)
        self.norm2 = nn.LayerNorm(width, elementwise_affine=False)
        self.mlp = nn.Sequential(
            nn.Linear(width, mlp_ratio * width), nn.GELU(), nn.Linear(mlp_ratio * width, width)
        )
        self.ada = nn.Linear(width, 6 * width)
        nn.init.zeros_(self.ada.weight)
        nn.init.zeros_(self.ada.bias)

    def forward(self, x: Tensor, c: Tensor) -> Tensor:
        s1, b1, g1, s2, b2, g2 = self.ada(c)[:, None].chunk(6, dim=-1)
        h = self.norm1(x) * (1 + s1) + b1
        x = x + g1 * self.attn(h, h, h, need_weights=False)[0]
        h = self.norm2(x) * (1 + s2) + b2
        return x + g2 * self.mlp(h)


class SmallFlowModel(nn.Module):
    """v(x_t, t | obs, past actions): obs tokens (one per history frame) + one token per executed past
    action + action tokens -> velocity per action token. ``cond`` is ``(obs, past, past_pad)``."""

    def __init__(self, config: SmallFlowFCConfig, obs_dim: int, action_dim: int):
        super().__init__()
        self.config = config
        w = config.width
        self.action_dim = action_dim
        self.obs_in = nn.Linear(obs_dim, w)
        self.act_in = nn.Linear(config.max_action_dim, w)
        self.past_in = nn.Linear(config.max_action_dim, w)
        self.past_pad = nn.Parameter(torch.zeros(1, 1, w))
        n_cond = len(config.obs_history) + config.action_history
        self.n_cond = n_cond
        self.pos = nn.Parameter(torch.zeros(1, n_cond + config.chunk_size, w))
        nn.init.normal_(self.pos, std=0.02)
        self.time_mlp = nn.Sequential(nn.Linear(w, w), nn.SiLU(), nn.Linear(w, w))
        self.blocks = nn.ModuleList(
            Block(w, config.heads, config.mlp_ratio, config.dropout) for _ in range(config.depth)
        )
        self.norm = nn.LayerNorm(w)
        self.out = nn.Linear(w, config.max_action_dim)
        self.rtc_processor: RTCProcessor | None = None  # set by the policy (init_rtc_processor)

    def sample_noise(self, shape, device) -> Tensor:
        return sample_noise(shape, device)

    def encode_cond(self, cond: tuple[Tensor, Tensor, Tensor]) -> Tensor:
        obs, past, past_pad = cond
        tokens = [self.obs_in(obs)]
        if self.config.action_history:
            pad = past_pad[..., None].to(obs.dtype)
            tokens.append(self.past_in(past) * (1 - pad) + self.past_pad * pad)
        return torch.cat(tokens, dim=1)

    def denoise_step(self, cond, x_t: Tensor, timestep: Tensor) -> Tensor:
        c = self.time_mlp(_time_embedding(timestep, self.config.width))
        h_cond = cond if isinstance(cond, Tensor) else self.encode_cond(cond)
        h = torch.cat([h_cond, self.act_in(x_t)], dim=1) + self.pos
        for blk in self.blocks:
            h = blk(h, c)
        return self.out(self.norm(h[:, h_cond.shape[1] :]))

    @torch.no_grad()
    def sample_actions(
        self, cond, noise: Tensor | None = None, num_steps: int | None = None, **rtc_kwargs
    ) -> Tensor:
        num_steps = num_steps or self.config.num_inference_steps
        obs = cond[0]
        if noise is None:
            noise = self.sample_noise(
                (obs.shape[0], self.config.chunk_size, self.config.max_action_dim), obs.device
            )
        # The condition tokens do not depend on x_t or t: encode them once per chunk.
        cond = self.encode_cond(cond)
        rtc_cfg = getattr(self.config, "rtc_config", None)
        return euler_integrate(
            lambda x, t: self.denoise_step(cond=cond, x_t=x, timestep=t),
            noise,
            num_steps,
            rtc_processor=self.rtc_processor,
            rtc_enabled=self.rtc_processor is not None and rtc_cfg is not None and rtc_cfg.enabled,
            inference_delay=rtc_kwargs.get("inference_delay"),
            prev_chunk_left_over=rtc_kwargs.get("prev_chunk_left_over"),
            execution_horizon=rtc_kwargs.get("execution_horizon"),
        )


def _added_inputs(config: SmallFlowFCConfig) -> list[tuple[str, str, int]]:
    """The inputs the preprocessor adds beyond the dataset's features, in the model's order: (key,
    the option that adds it, width), for the options that are on."""
    widths = (
        (OBS_TCP, "tcp_features", 3 if config.tcp_features else 0),
        (OBS_RELATIVE, "relative_positions", relative_dim(config.relative_positions)),
        (OBS_NEAREST, "nearest_first", nearest_dim(config.nearest_first, config.relative_positions)),
        (OBS_OFFSETS, "object_offsets", object_offsets_dim(config.object_offsets)),
    )
    return [(key, option, width) for key, option, width in widths if width]


class SmallFlowPolicy(PreTrainedPolicy):
    """The unsteered policy (LeRobot's queue-based select_action, observation history)."""

    config_class = SmallFlowFCConfig
    name = "smallflow"
    _warned_chunk_history = False

    def __init__(self, config: SmallFlowFCConfig, **kwargs):
        super().__init__(config)
        config.validate_features()
        self.config = config
        self.obs_keys = [k for k in OBS_KEYS if k in config.input_features]
        obs_dim = sum(config.input_features[k].shape[0] for k in self.obs_keys)
        self._added_by = {}  # input key -> the option whose preprocessor step adds it
        for key, option, width in _added_inputs(config):
            self.obs_keys.append(key)
            self._added_by[key] = option
            obs_dim += width
        self.model = SmallFlowModel(config, obs_dim, config.action_feature.shape[0])
        self.init_rtc_processor()
        self.reset()

    def get_optim_params(self):
        return self.parameters()

    def supports_rtc(self) -> bool:
        return True

    def chunk_inference_spec(self) -> ChunkPolicySpec:
        """LeRobot's chunk runners (``--inference.type=rtc``, remote serving) call
        :meth:`predict_action_chunk` once per chunk, with the current observation only: every
        ``obs_history`` slot is then that frame, as whenever the policy is given no history.

        LeRobot's default refuses any ``observation_delta_indices`` other than ``[0]``, which
        here say how the policy was trained (and how ``select_action`` stacks the frames it saw
        each tick), not what a chunk call needs.
        """
        config = self.config
        if config.action_history:
            # The executed actions it conditions on reach only select_action.
            raise InvalidInputError(
                f"smallflow_fc with action_history={config.action_history} conditions on the actions "
                "executed each tick, which chunk inference does not pass"
            )
        if len(config.obs_history) > 1 and not self._warned_chunk_history:
            self._warned_chunk_history = True
            logger.warning(
                "smallflow_fc under chunk inference: its obs_history %s gets the current frame in every "
                "slot (LeRobot's chunk runners pass one observation per chunk); it acts worse than under "
                "--inference.type=sync, where it sees each tick (docs/runners.md)",
                list(config.obs_history),
            )
        modes = (ExecutionMode.CHUNK, ExecutionMode.RTC_GUIDED)
        return ChunkPolicySpec(
            prediction_steps=config.chunk_size, execution_steps=config.n_action_steps, modes=modes
        )

    def init_rtc_processor(self):
        """As pi0.5's: an RTC processor when ``rtc_config`` is set (``lerobot-rollout
        --inference.type=rtc`` sets it, then calls this), read by the flow loop from the model."""
        cfg = getattr(self.config, "rtc_config", None)
        self.rtc_processor = RTCProcessor(cfg) if cfg is not None else None
        self.model.rtc_processor = self.rtc_processor

    def reset(self):
        self._action_queue = deque([], maxlen=self.config.n_action_steps)
        self._history: deque = deque([], maxlen=-min(self.config.obs_history) + 1)
        self._executed: deque = deque([], maxlen=self.config.action_history or None)

    def _cond(self, batch: dict[str, Tensor]) -> tuple[Tensor, Tensor, Tensor]:
        parts = []
        for k in self.obs_keys:
            if k not in batch:
                raise MissingInputError(
                    f"smallflow_fc needs {k!r} in its batch; run the policy's own preprocessor "
                    "(make_pre_post_processors) before it"
                    + (f" ({self._added_by[k]} adds it)" if k in self._added_by else "")
                )
            v = batch[k]
            if v.dim() == 2:  # no history given: the current frame stands for all of them
                v = v[:, None].expand(-1, len(self.config.obs_history), -1)
            parts.append(v)
        obs = torch.cat(parts, dim=-1).float()
        if self.config.obs_clip is not None:
            obs = obs.clamp(-self.config.obs_clip, self.config.obs_clip)
        b, h, a = obs.shape[0], self.config.action_history, self.config.max_action_dim
        past = batch.get(PAST)
        if past is None:  # nothing executed yet: every past slot is padding
            past = obs.new_zeros(b, h, a)
            pad = torch.ones(b, h, dtype=torch.bool, device=obs.device)
        else:
            past = F.pad(past.float(), (0, a - past.shape[-1]))
            pad = batch[PAST_PAD]
        return obs, past, pad

    def _with_executed(self, batch: dict[str, Tensor]) -> dict[str, Tensor]:
        """Add the last ``action_history`` executed actions (oldest first; missing ones padded)."""
        h = self.config.action_history
        if h == 0 or not self._executed:
            return batch
        done = list(self._executed)
        ref = done[-1]
        missing = h - len(done)
        past = torch.stack([torch.zeros_like(ref)] * missing + done, dim=1)
        pad = torch.zeros(ref.shape[0], h, dtype=torch.bool, device=ref.device)
        pad[:, :missing] = True
        return {**batch, PAST: past, PAST_PAD: pad}

    def _with_history(self, batch: dict[str, Tensor]) -> dict[str, Tensor]:
        self._history.append({k: batch[k] for k in self.obs_keys})
        return self._stacked(batch)

    def _stacked(self, batch: dict[str, Tensor]) -> dict[str, Tensor]:
        out = dict(batch)
        for k in self.obs_keys:
            frames = []
            for off in self.config.obs_history:
                i = len(self._history) - 1 + off
                frames.append(self._history[max(i, 0)][k])  # before the episode began: its first frame
            out[k] = torch.stack(frames, dim=1)
        return out

    def history_batch(self, batch: dict[str, Tensor]) -> dict[str, Tensor]:
        """``batch`` with the history held now (observation frames, executed actions) stacked as
        ``select_action`` passes it to ``predict_action_chunk``, without adding to it: for a loop
        that :meth:`observe` s every tick and samples chunks itself (RTC's)."""
        return self._with_executed(self._stacked(batch))

    def observe(self, batch: dict[str, Tensor], executed_action: Tensor | None = None) -> None:
        """Take one step the policy did not choose (e.g. an expert's, before a hand-over) as its own
        past: ``batch`` (preprocessed) joins the observation history and, with ``action_history``,
        ``executed_action`` (normalised) the executed actions."""
        self._with_history(batch)
        if self.config.action_history and executed_action is not None:
            self._executed.append(executed_action)

    @torch.no_grad()
    def predict_action_chunk(self, batch: dict[str, Tensor], **kwargs) -> Tensor:
        self.eval()
        rtc = {
            k: kwargs[k]
            for k in ("inference_delay", "prev_chunk_left_over", "execution_horizon")
            if k in kwargs
        }
        actions = self.model.sample_actions(
            self._cond(batch), noise=kwargs.get("noise"), num_steps=kwargs.get("num_steps"), **rtc
        )
        return actions[:, :, : self.config.action_feature.shape[0]]

    @torch.no_grad()
    def select_action(self, batch: dict[str, Tensor], **kwargs) -> Tensor:
        self.eval()
        hist = self._with_executed(self._with_history(batch))
        if len(self._action_queue) == 0:
            chunk = self.predict_action_chunk(hist)[:, : self.config.n_action_steps]
            self._action_queue.extend(chunk.transpose(0, 1))
        action = self._action_queue.popleft()
        if self.config.action_history:
            self._executed.append(action)
        return action

    def forward(self, batch: dict[str, Tensor], reduction: str = "mean") -> tuple[Tensor, dict]:
        h = self.config.action_history
        actions = batch["action"].float()
        is_pad = batch.get("action_is_pad")
        if h and actions.shape[1] == h + self.config.chunk_size:
            # LeRobot loads action frames -h..chunk-1: the first h are this frame's executed past.
            batch = {
                **batch,
                PAST: actions[:, :h],
                PAST_PAD: is_pad[:, :h]
                if is_pad is not None
                else torch.zeros(actions.shape[0], h, dtype=torch.bool, device=actions.device),
            }
            actions = actions[:, h:]
            if is_pad is not None:
                is_pad = is_pad[:, h:]
            if self.training and self.config.action_history_dropout > 0:
                hide = (
                    torch.rand(actions.shape[0], 1, device=actions.device)
                    < self.config.action_history_dropout
                )
                batch[PAST_PAD] = batch[PAST_PAD] | hide
        cond = self._cond(batch)
        a = actions.shape[-1]
        if a < self.config.max_action_dim:
            actions = F.pad(actions, (0, self.config.max_action_dim - a))
        b = actions.shape[0]
        noise = self.model.sample_noise(actions.shape, actions.device)
        t = sample_time_beta(
            b,
            actions.device,
            alpha=self.config.time_sampling_beta_alpha,
            beta=self.config.time_sampling_beta_beta,
            scale=self.config.time_sampling_scale,
            offset=self.config.time_sampling_offset,
        )
        x_t = t[:, None, None] * noise + (1 - t[:, None, None]) * actions
        u_t = noise - actions
        v_t = self.model.denoise_step(cond, x_t, t)
        loss = F.mse_loss(v_t, u_t, reduction="none")[..., :a]
        if is_pad is not None:
            loss = loss * (~is_pad)[..., None]
        if reduction == "none":
            return loss.mean(dim=(1, 2)), {}
        loss = loss.mean()
        return loss, {"loss": loss.item()}


class SmallFlowFCPolicy(FlowSteeringMixin, SmallFlowPolicy):
    config_class = SmallFlowFCConfig
    name = "smallflow_fc"
    flow_module_attr = "model"
