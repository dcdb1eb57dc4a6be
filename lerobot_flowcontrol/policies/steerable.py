"""Steering for any LeRobot policy that samples actions with LeRobot's Euler flow loop.

:class:`FlowSteeringMixin` goes *before* the parent policy class (``class PI05FCPolicy(
FlowSteeringMixin, PI05Policy)``). It never changes the parent's code path when there is no
steering input: ``predict_action_chunk`` then calls the parent with exactly the caller's arguments,
so actions are bit-identical. With an input it

1. normalises the raw user action with the policy's own action statistics,
2. samples the noise the parent would have sampled (same RNG call), writes the user action into it
   (:func:`lerobot_flowcontrol.steering.initial_condition`) and passes it as ``noise=``,
3. wraps the flow module's ``denoise_step`` for the duration of the call, which is how the
   K-step perturbation and the diagnostics reach the unchanged Euler loop.

A steering input reaches the policy in one of three ways, the first that is set wins:
``predict_action_chunk(batch, steer_action=u)``; ``policy.set_steering(u)`` (held until
``clear_steering()``); or ``policy.steering_source``, a callable polled once per chunk that returns
the current raw action or None (a key source adapter plugs in here).
"""

from __future__ import annotations

import contextlib
import functools
from dataclasses import replace
from typing import Any, Callable

import torch
from torch import Tensor

from lerobot_flowcontrol.baselines import BASELINE_MODES, invert, override, partial_noising, partial_start, target_chunk
from lerobot_flowcontrol.steering import (
    SteeredVelocity,
    SteeringConfig,
    SteeringDiagnostics,
    check_user_action,
    expand_user_action,
    initial_condition,
    resolve_dims,
    steer_mask,
)

from .normalization import ActionNormalizer


class SteeringUnavailableError(RuntimeError):
    pass


class WeightsNotLoadedError(RuntimeError):
    pass


class FlowSteeringMixin:
    """Adds steering to a flow-matching policy. Subclasses name the flow module (``flow_module``)."""

    #: set by subclasses: the attribute holding the module with ``denoise_step`` / ``sample_noise``.
    flow_module_attr: str = "model"

    # -- state ----------------------------------------------------------------------------------
    def _steering_state(self) -> dict[str, Any]:
        # Lazily created so the parent's __init__ runs untouched.
        st = self.__dict__.get("_fc_state")
        if st is None:
            st = {"held": None, "held_normalized": False, "source": None, "normalizer": None,
                  "diagnostics": None, "last_input": None, "mask": None}
            self.__dict__["_fc_state"] = st
        return st

    @property
    def steering_config(self) -> SteeringConfig:
        return self.config.steering

    @property
    def action_dim(self) -> int:
        return int(self.config.output_features["action"].shape[0])

    @property
    def action_normalizer(self) -> ActionNormalizer | None:
        return self._steering_state()["normalizer"]

    def set_action_normalizer(self, normalizer: ActionNormalizer | None) -> None:
        self._steering_state()["normalizer"] = normalizer

    @property
    def steering_source(self) -> Callable[[], Tensor | None] | None:
        return self._steering_state()["source"]

    @steering_source.setter
    def steering_source(self, source: Callable[[], Tensor | None] | None) -> None:
        self._steering_state()["source"] = source

    @property
    def last_steering_diagnostics(self) -> SteeringDiagnostics | None:
        """Diagnostics of the last chunk, or None if it was not steered."""
        st = self._steering_state()
        if callable(st["diagnostics"]):
            st["diagnostics"] = st["diagnostics"]()
        return st["diagnostics"]

    def set_steering(self, action: Tensor | None, *, normalized: bool = False, dims: list[int] | None = None,
                     signature: Any = None) -> None:
        """Hold a steering input (raw robot units unless ``normalized``) until cleared.

        ``action`` is ``(A,)``, ``(T, A)`` or batched; ``dims`` overrides ``steering.dims`` for it.
        ``signature`` (hashable, e.g. the held keys) is what re-planning compares: a keyboard input
        whose IK action drifts with the joint state is "unchanged" while the same keys are held.
        Without it the action values themselves are compared.
        """
        st = self._steering_state()
        st["held"] = None if action is None else torch.as_tensor(action, dtype=torch.float32)
        st["held_normalized"] = normalized
        st["held_dims"] = None if dims is None else list(dims)
        st["held_signature"] = signature

    def clear_steering(self) -> None:
        self.set_steering(None)

    # -- resolving the input ----------------------------------------------------------------------
    def _current_input(self, explicit: Tensor | None, explicit_normalized: bool):
        """The steering input for this chunk: (action, normalised?, dims or None, signature or None)."""
        st = self._steering_state()
        if explicit is not None:
            return torch.as_tensor(explicit, dtype=torch.float32), explicit_normalized, None, None
        if st["held"] is not None:
            return st["held"], st["held_normalized"], st.get("held_dims"), st.get("held_signature")
        if st["source"] is not None or getattr(self.config, "key_source", None):
            return self._poll_source()
        return None, False, None, None

    def _poll_source(self):
        """Read the steering source once: (action, normalised?, dims, signature)."""
        st = self._steering_state()
        if st["source"] is None and getattr(self.config, "key_source", None):
            from lerobot_flowcontrol.keyboard.policy_source import KeyboardPolicySource

            st["source"] = KeyboardPolicySource.from_policy_config(self.config)
        u = st["source"]()
        if u is None:
            return None, False, None, None
        # A source may return a plain action or an object with .action / .dims / .signature (keyboard).
        dims = getattr(u, "dims", None)
        sig = getattr(u, "signature", None)
        u = getattr(u, "action", u)
        return torch.as_tensor(u, dtype=torch.float32), False, (list(dims) if dims is not None else None), sig

    def normalize_steering_action(self, u: Tensor) -> Tensor:
        norm = self.action_normalizer
        if norm is None:
            raise SteeringUnavailableError(
                "steering input is in robot units but this policy has no action statistics; load it "
                "with from_pretrained from a checkpoint that has policy_preprocessor files, call "
                "policy.set_action_normalizer(ActionNormalizer.from_stats(stats, mode)), or pass "
                "steer_normalized=True"
            )
        return norm.normalize(u)

    # -- the steered call -------------------------------------------------------------------------
    @contextlib.contextmanager
    def _velocity_hook(self, steer: SteeredVelocity):
        module = getattr(self, self.flow_module_attr)
        original = module.denoise_step
        apply = steer.apply

        def hooked(*args, **kwargs):
            return apply(original(*args, **kwargs))

        module.denoise_step = hooked
        try:
            yield
        finally:
            del module.denoise_step

    def _noise_shape(self, batch_size: int) -> tuple[int, int, int]:
        return (batch_size, self.config.chunk_size, self.config.max_action_dim)

    def _batch_size_and_device(self, batch: dict[str, Any]) -> tuple[int, torch.device]:
        for v in batch.values():
            if isinstance(v, Tensor) and v.dim() > 0:
                return int(v.shape[0]), v.device
        raise ValueError("cannot infer the batch size: the batch has no tensors")

    @torch.no_grad()
    def predict_action_chunk(self, batch: dict[str, Tensor], **kwargs) -> Tensor:
        steer_action = kwargs.pop("steer_action", None)
        steer_normalized = bool(kwargs.pop("steer_normalized", False))
        steer_dims = kwargs.pop("steer_dims", None)
        cfg = self.steering_config
        st = self._steering_state()
        u, normalized, src_dims, sig = self._current_input(steer_action, steer_normalized)
        if steer_dims is not None:
            src_dims = list(steer_dims)
        st["last_input"] = self._signature(u, sig)
        if u is not None:
            u = check_user_action(u, self.action_dim, cfg)
        if u is None or cfg.tau == 0:
            st["diagnostics"] = None
            return super().predict_action_chunk(batch, **kwargs)

        bsize, device = self._batch_size_and_device(batch)
        if u.dim() == 1:
            u = u[None]
        if u.dim() == 2 and u.shape[0] != bsize:
            u = u[None]  # (T, A): one time-varying action for the whole batch
        u = u.to(device)
        u_norm = u if normalized else self.normalize_steering_action(u)
        module = getattr(self, self.flow_module_attr)
        shape = self._noise_shape(bsize)
        noise = kwargs.pop("noise", None)
        if noise is None:
            noise = module.sample_noise(shape, device)
        mask = self._mask(shape, cfg, src_dims, device)
        u_full = expand_user_action(u_norm, shape)
        x_init = initial_condition(noise, u_full, mask, cfg)
        num_steps = kwargs.get("num_steps") or self.config.num_inference_steps
        if cfg.mode in BASELINE_MODES:
            return self._baseline_chunk(batch, noise, u_full, mask, cfg, num_steps, kwargs)
        steer = SteeredVelocity(u_full, mask, cfg, num_steps)
        with self._velocity_hook(steer):
            actions = super().predict_action_chunk(batch, noise=x_init, **kwargs)
        a = actions.shape[-1]
        # Computed when first read: most control loops never look at them.
        st["diagnostics"] = functools.partial(steer.diagnostics, x_init[..., :a], actions, mask[..., :a])
        return actions

    def _baseline_chunk(self, batch, noise: Tensor, u_full: Tensor, mask: Tensor, cfg: SteeringConfig, num_steps: int,
                        kwargs: dict) -> Tensor:
        """Partial noising, flow inversion or override (``baselines.py``), for comparison."""
        module = getattr(self, self.flow_module_attr)
        original = module.denoise_step
        captured: dict = {}

        def capture(*args, **kw):  # the model's other inputs, for the inverse ODE
            captured["args"], captured["kw"] = args, kw
            return original(*args, **kw)

        module.denoise_step = capture
        try:
            reference = super().predict_action_chunk(batch, noise=noise.clone(), **kwargs)
        finally:
            del module.denoise_step
        a = reference.shape[-1]
        ref_full = noise.clone()
        ref_full[..., :a] = reference
        target = target_chunk(ref_full, u_full, mask, cfg.scale)
        if cfg.mode == "override":
            actions = override(ref_full, u_full, mask, cfg.scale)[..., :a]
        elif cfg.mode == "partial":
            skip = partial_start(cfg.gamma, num_steps)
            step = {"k": 0}

            def skipping(*args, **kw):  # steps above t = gamma are not taken (nor paid for)
                step["k"] += 1
                return torch.zeros_like(kw["x_t"]) if step["k"] <= skip else original(*args, **kw)

            module.denoise_step = skipping
            try:
                actions = super().predict_action_chunk(batch, noise=partial_noising(noise, target, cfg.gamma), **kwargs)
            finally:
                del module.denoise_step
        else:  # inversion
            args, kw = captured["args"], captured["kw"]
            z = invert(lambda x, t: original(*args, **{**kw, "x_t": x, "timestep": t}), target, num_steps)
            actions = super().predict_action_chunk(batch, noise=z, **kwargs)
        diag = SteeredVelocity(u_full, mask, replace(cfg, perturb_steps=0), num_steps)
        self._steering_state()["diagnostics"] = functools.partial(diag.diagnostics, target[..., :a], actions, mask[..., :a])
        return actions

    def _mask(self, shape, cfg: SteeringConfig, dims: list[int] | None, device) -> Tensor:
        """The steered-entry mask, rebuilt only when its inputs change (not every chunk)."""
        # Keyed on the requested dims: resolving and validating them runs only when they change.
        key = (tuple(shape[1:]), cfg.tau, tuple(cfg.dims if dims is None else dims), str(device))
        st = self._steering_state()
        if st["mask"] is None or st["mask"][0] != key:
            dims = resolve_dims(cfg if dims is None else replace(cfg, dims=dims), self.action_dim)
            st["mask"] = (key, steer_mask(shape, cfg.tau, dims, device=device))
        return st["mask"][1]

    @staticmethod
    def _signature(u: Tensor | None, sig=None):
        """What re-planning compares: the input's signature when it has one, else its values."""
        if u is None:
            return None
        return sig if sig is not None else u.detach().clone()

    @staticmethod
    def _same(a, b) -> bool:
        if isinstance(a, Tensor) or isinstance(b, Tensor):
            return isinstance(a, Tensor) and isinstance(b, Tensor) and a.shape == b.shape and torch.equal(a, b)
        return a == b

    @torch.no_grad()
    def select_action(self, batch: dict[str, Tensor], **kwargs) -> Tensor:
        """The parent's queued select_action, plus re-planning when the steering input changes.

        When the input (held, or read from the source) differs from the one the queued chunk was
        made with, the queue is dropped so the next action comes from a fresh steered chunk.
        """
        st = self._steering_state()
        if getattr(self.config, "replan_on_steering_change", True) and len(self._action_queue) > 0:
            source_sig = None
            if st["held"] is None and (st["source"] is not None or getattr(self.config, "key_source", None)):
                current, _, cur_dims, source_sig = self._poll_source()
                # The source is polled once per tick; hold this reading for predict_action_chunk.
                self.set_steering(current, dims=cur_dims, signature=source_sig)
                held_from_source = True
            else:
                current, _, cur_dims, source_sig = self._current_input(None, False)
                held_from_source = False
            if not self._same(self._signature(current, source_sig), st["last_input"]):
                self._action_queue.clear()
            try:
                return super().select_action(batch, **kwargs)
            finally:
                if held_from_source:
                    self.clear_steering()
        return super().select_action(batch, **kwargs)

    # -- loading ----------------------------------------------------------------------------------
    def load_state_dict(self, state_dict, strict: bool = True, assign: bool = False):
        # Records what the parent's from_pretrained loaded: it swallows failures and returns a
        # randomly initialised model, which from_pretrained_checked turns into an error.
        rec = self.__dict__.setdefault("_fc_load_report", {})
        try:
            result = super().load_state_dict(state_dict, strict=strict, assign=assign)
        except Exception as e:  # noqa: BLE001 - re-raised; recorded for the caller's error message
            rec["error"] = str(e)
            raise
        rec["missing"] = list(result.missing_keys)
        rec["unexpected"] = list(result.unexpected_keys)
        rec["loaded"] = True
        return result

    @classmethod
    def from_pretrained(cls, pretrained_name_or_path, *args, **kwargs):
        policy = super().from_pretrained(pretrained_name_or_path, *args, **kwargs)
        check = getattr(policy.config, "check_weights_loaded", True)
        rep = policy.__dict__.get("_fc_load_report", {})
        if check:
            problem = None
            if rep.get("error"):
                problem = f"loading the weights failed: {rep['error']}"
            elif not rep.get("loaded"):
                problem = "no weights were loaded (model.safetensors missing or unreadable)"
            elif rep.get("missing") or rep.get("unexpected"):
                problem = (f"{len(rep['missing'])} missing keys (e.g. {rep['missing'][:3]}), "
                           f"{len(rep['unexpected'])} unexpected keys (e.g. {rep['unexpected'][:3]})")
            if problem:
                raise WeightsNotLoadedError(
                    f"{cls.__name__}.from_pretrained({pretrained_name_or_path!s}): {problem}. The parent "
                    "class would have returned a randomly initialised policy. Check that config.json "
                    "(max_action_dim, variants, chunk_size) matches the checkpoint, or set "
                    "check_weights_loaded=false to accept it."
                )
        path = _local_dir(pretrained_name_or_path, kwargs)
        if path is not None:
            policy.set_action_normalizer(ActionNormalizer.from_pretrained_dir(path))
        return policy


def _local_dir(name_or_path, kwargs) -> str | None:
    from pathlib import Path

    p = Path(str(name_or_path))
    if p.is_dir():
        return str(p)
    try:  # a hub id already in the local cache
        from huggingface_hub import snapshot_download

        return snapshot_download(str(name_or_path), local_files_only=True, revision=kwargs.get("revision"))
    except Exception:  # noqa: BLE001 - no cached copy: steering then needs an explicit normaliser
        return None
