"""The small flow-matching policy: a transformer action expert with adaLN time conditioning."""

from __future__ import annotations

import math
from collections import deque

import torch
import torch.nn.functional as F  # noqa: N812
from lerobot.policies.common.flow_matching import euler_integrate, sample_noise, sample_time_beta
from lerobot.policies.pretrained import PreTrainedPolicy
from torch import Tensor, nn

from ..steerable import FlowSteeringMixin
from .configuration_smallflow_fc import SmallFlowFCConfig

OBS_KEYS = ("observation.state", "observation.environment_state")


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
        self.mlp = nn.Sequential(nn.Linear(width, mlp_ratio * width), nn.GELU(), nn.Linear(mlp_ratio * width, width))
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
    """v(x_t, t | obs): obs tokens (one per history frame) + action tokens -> velocity per action token."""

    def __init__(self, config: SmallFlowFCConfig, obs_dim: int, action_dim: int):
        super().__init__()
        self.config = config
        w = config.width
        self.action_dim = action_dim
        self.obs_in = nn.Linear(obs_dim, w)
        self.act_in = nn.Linear(config.max_action_dim, w)
        self.pos = nn.Parameter(torch.zeros(1, len(config.obs_history) + config.chunk_size, w))
        nn.init.normal_(self.pos, std=0.02)
        self.time_mlp = nn.Sequential(nn.Linear(w, w), nn.SiLU(), nn.Linear(w, w))
        self.blocks = nn.ModuleList(Block(w, config.heads, config.mlp_ratio, config.dropout) for _ in range(config.depth))
        self.norm = nn.LayerNorm(w)
        self.out = nn.Linear(w, config.max_action_dim)

    def sample_noise(self, shape, device) -> Tensor:
        return sample_noise(shape, device)

    def denoise_step(self, cond: Tensor, x_t: Tensor, timestep: Tensor) -> Tensor:
        c = self.time_mlp(_time_embedding(timestep, self.config.width))
        h = torch.cat([self.obs_in(cond), self.act_in(x_t)], dim=1) + self.pos
        for blk in self.blocks:
            h = blk(h, c)
        return self.out(self.norm(h[:, cond.shape[1]:]))

    @torch.no_grad()
    def sample_actions(self, cond: Tensor, noise: Tensor | None = None, num_steps: int | None = None) -> Tensor:
        num_steps = num_steps or self.config.num_inference_steps
        if noise is None:
            noise = self.sample_noise((cond.shape[0], self.config.chunk_size, self.config.max_action_dim), cond.device)
        return euler_integrate(lambda x, t: self.denoise_step(cond=cond, x_t=x, timestep=t), noise, num_steps)


class SmallFlowPolicy(PreTrainedPolicy):
    """The unsteered policy (LeRobot's queue-based select_action, observation history)."""

    config_class = SmallFlowFCConfig
    name = "smallflow"

    def __init__(self, config: SmallFlowFCConfig, **kwargs):
        super().__init__(config)
        config.validate_features()
        self.config = config
        self.obs_keys = [k for k in OBS_KEYS if k in config.input_features]
        obs_dim = sum(config.input_features[k].shape[0] for k in self.obs_keys)
        self.model = SmallFlowModel(config, obs_dim, config.action_feature.shape[0])
        self.reset()

    def get_optim_params(self):
        return self.parameters()

    def reset(self):
        self._action_queue = deque([], maxlen=self.config.n_action_steps)
        self._history: deque = deque([], maxlen=-min(self.config.obs_history) + 1)

    def _cond(self, batch: dict[str, Tensor]) -> Tensor:
        parts = []
        for k in self.obs_keys:
            v = batch[k]
            if v.dim() == 2:  # no history given: the current frame stands for all of them
                v = v[:, None].expand(-1, len(self.config.obs_history), -1)
            parts.append(v)
        return torch.cat(parts, dim=-1).float()

    def _with_history(self, batch: dict[str, Tensor]) -> dict[str, Tensor]:
        self._history.append({k: batch[k] for k in self.obs_keys})
        out = dict(batch)
        for k in self.obs_keys:
            frames = []
            for off in self.config.obs_history:
                i = len(self._history) - 1 + off
                frames.append(self._history[max(i, 0)][k])  # before the episode began: its first frame
            out[k] = torch.stack(frames, dim=1)
        return out

    @torch.no_grad()
    def predict_action_chunk(self, batch: dict[str, Tensor], **kwargs) -> Tensor:
        self.eval()
        actions = self.model.sample_actions(self._cond(batch), noise=kwargs.get("noise"), num_steps=kwargs.get("num_steps"))
        return actions[:, :, : self.config.action_feature.shape[0]]

    @torch.no_grad()
    def select_action(self, batch: dict[str, Tensor], **kwargs) -> Tensor:
        self.eval()
        hist = self._with_history(batch)
        if len(self._action_queue) == 0:
            chunk = self.predict_action_chunk(hist)[:, : self.config.n_action_steps]
            self._action_queue.extend(chunk.transpose(0, 1))
        return self._action_queue.popleft()

    def forward(self, batch: dict[str, Tensor], reduction: str = "mean") -> tuple[Tensor, dict]:
        cond = self._cond(batch)
        actions = batch["action"].float()
        a = actions.shape[-1]
        if a < self.config.max_action_dim:
            actions = F.pad(actions, (0, self.config.max_action_dim - a))
        b = actions.shape[0]
        noise = self.model.sample_noise(actions.shape, actions.device)
        t = sample_time_beta(b, actions.device, alpha=self.config.time_sampling_beta_alpha, beta=self.config.time_sampling_beta_beta,
                             scale=self.config.time_sampling_scale, offset=self.config.time_sampling_offset)
        x_t = t[:, None, None] * noise + (1 - t[:, None, None]) * actions
        u_t = noise - actions
        v_t = self.model.denoise_step(cond, x_t, t)
        loss = F.mse_loss(v_t, u_t, reduction="none")[..., :a]
        if "action_is_pad" in batch:
            loss = loss * (~batch["action_is_pad"])[..., None]
        if reduction == "none":
            return loss.mean(dim=(1, 2)), {}
        loss = loss.mean()
        return loss, {"loss": loss.item()}


class SmallFlowFCPolicy(FlowSteeringMixin, SmallFlowPolicy):
    config_class = SmallFlowFCConfig
    name = "smallflow_fc"
    flow_module_attr = "model"
