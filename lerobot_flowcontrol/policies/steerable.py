"""Steering for any LeRobot policy that samples actions with LeRobot's Euler flow loop.

:class:`FlowSteeringMixin` goes *before* the parent policy class (``class PI05FCPolicy(
FlowSteeringMixin, PI05Policy)``). It never changes the parent's code path when there is no
steering input: ``predict_action_chunk`` then calls the parent with exactly the caller's arguments,
so actions are bit-identical. With an input it

1. normalises the raw user action with the policy's own action statistics,
2. samples the noise the parent would have sampled (same RNG call), and
3. hands noise and input to the strategy that ``steering.mode`` names (flow control itself, or a
   rival method of :mod:`lerobot_flowcontrol.baselines`), which samples through the policy's
   :class:`~lerobot_flowcontrol.core.strategy.FlowSampler`: the parent's own
   ``predict_action_chunk(batch, noise=...)``, with a velocity hook around each Euler step.

What the hook relies on in LeRobot's flow loop (``tests`` check each, so a LeRobot change that
breaks one fails loudly): the flow module's ``sample_actions`` passes ``noise=`` through as the
state at t = 1 and calls ``euler_integrate`` with a function that looks ``self.denoise_step`` up on
the module *at every step* and passes ``x_t=`` and ``timestep=`` by keyword; ``euler_integrate``
takes ``num_steps`` steps of ``x <- x + dt * v`` with ``dt = -1 / num_steps``; and the parent's
``select_action`` pops from the queue LeRobot's ``count_queued_actions`` / ``drop_queued_actions``
read and clear (``self._action_queue``; SmolVLA's ``self._queues["action"]``) and samples a fresh chunk through
``predict_action_chunk`` (``smolvla_fc`` makes SmolVLA's do so). :meth:`FlowSteeringMixin.velocity_hook`
installs the hook as an instance attribute of the flow module for the duration of a call.

A steering input reaches the policy in one of three ways, the first that is set wins:
``predict_action_chunk(batch, steer_action=u)``; ``policy.set_steering(u)`` (held until
``clear_steering()``); or ``policy.steering_source``, a callable polled once per control tick
with the observation the policy receives, in robot units (``{"observation.state": ...}``,
un-normalised with the policy's own statistics; empty when it has none), that returns the current
raw action or None (``--policy.key_source`` builds one through
:mod:`lerobot_flowcontrol.policies.key_sources`). ``reset()`` restarts a source that has ``restart``
(a scripted schedule starts again with each episode).

Experiments read what they need through public seams: :attr:`FlowSteeringMixin.steering_state`,
:attr:`~FlowSteeringMixin.last_steering_diagnostics`, :meth:`~FlowSteeringMixin.observe_chunks` (a
callback per fresh chunk) and :meth:`~FlowSteeringMixin.sample_unsteered`.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import torch
from lerobot.utils.constants import OBS_STATE
from torch import Tensor

from lerobot_flowcontrol.baselines import BASELINE_STRATEGIES
from lerobot_flowcontrol.core.config import SteeringConfig
from lerobot_flowcontrol.core.errors import InvalidInputError, SteeringUnavailableError, WeightsNotLoadedError
from lerobot_flowcontrol.core.initial_condition import (
    check_user_action,
    expand_user_action,
    resolve_dims,
    steer_mask,
)
from lerobot_flowcontrol.core.normalization import ActionNormalizer
from lerobot_flowcontrol.core.strategy import FlowControl, SteeringStrategy, VelocityHook
from lerobot_flowcontrol.core.velocity import SteeringDiagnostics
from lerobot_flowcontrol.embodiment import (
    DEFAULT_EMBODIMENT,
    JOINT_POSITION,
    ActionLayout,
    Embodiment,
    get_embodiment,
)

from .common import policy_action_space_for
from .key_sources import build_steering_source
from .rtc import SteeredRTCProcessor, steered_rtc_processor

#: ``steering.mode`` -> the strategy that samples a steered chunk.
STRATEGIES: dict[str, SteeringStrategy] = {"set": FlowControl(), "add": FlowControl(), **BASELINE_STRATEGIES}

#: ``observer(batch, actions, steered)``: called after every chunk the policy samples itself.
ChunkObserver = Callable[[dict, Tensor, bool], None]

__all__ = [
    "ChunkObserver",
    "FlowSteeringMixin",
    "HeldInput",
    "STRATEGIES",
    "SteeringState",
    "SteeringUnavailableError",
    "WeightsNotLoadedError",
]


@dataclass
class HeldInput:
    """A steering input held until cleared: raw robot units unless ``normalized``."""

    action: Tensor
    normalized: bool = False
    dims: list[int] | None = None  # overrides steering.dims for this input
    signature: Any = None  # what re-planning compares (e.g. the held keys)
    level: float = 0.0  # the escalation level (steering.escalation): K rises with it


@dataclass
class SteeringState:
    """Everything steering keeps on a policy (created on first use, so the parent's __init__ runs untouched)."""

    held: HeldInput | None = None
    source: Callable[[dict], Any] | None = None
    normalizer: ActionNormalizer | None = None
    state_normalizer: ActionNormalizer | None = None  # observation.state's, for the steering source
    tick_batch: dict | None = None  # the observation select_action was given, while it runs
    # The last chunk's diagnostics, or a callable that computes them when first read.
    diagnostics: SteeringDiagnostics | Callable[[], SteeringDiagnostics] | None = None
    # What the queued chunk was made with (signature or values); re-planning compares to it.
    last_input: Any = None
    mask: tuple[tuple, Tensor] | None = None  # (key, mask): rebuilt only when its inputs change
    last_perturb_steps: int | None = None  # K of the last steered chunk (escalated or not)
    observers: list[ChunkObserver] = field(default_factory=list)
    load_report: dict = field(default_factory=dict)


class _ParentSampler:
    """The parent's ``predict_action_chunk`` as a :class:`~lerobot_flowcontrol.core.strategy.FlowSampler`."""

    def __init__(
        self,
        policy: FlowSteeringMixin,
        parent: Callable[..., Tensor],
        batch: dict,
        kwargs: dict,
        num_steps: int,
    ) -> None:
        self.policy, self.parent, self.batch, self.kwargs, self.num_steps = (
            policy,
            parent,
            batch,
            kwargs,
            num_steps,
        )

    def sample(self, noise: Tensor, hook: VelocityHook | None = None) -> Tensor:
        # A copy per call: a parent may rewrite its batch in place (SmolVLA's _prepare_batch), and
        # strategies sample more than once.
        if hook is None:
            return self.parent(dict(self.batch), noise=noise, **self.kwargs)
        with self.policy.velocity_hook(hook):
            return self.parent(dict(self.batch), noise=noise, **self.kwargs)


class FlowSteeringMixin:
    """Adds steering to a flow-matching policy. Subclasses name the flow module (``flow_module_attr``)."""

    #: set by subclasses: the attribute holding the module with ``denoise_step`` / ``sample_noise``.
    flow_module_attr: str = "model"

    # -- state ----------------------------------------------------------------------------------
    @property
    def steering_state(self) -> SteeringState:
        st = self.__dict__.get("_steering")
        if st is None:
            st = self.__dict__["_steering"] = SteeringState()
        return st

    @property
    def steering_config(self) -> SteeringConfig:
        return self.config.steering

    @property
    def embodiment(self) -> Embodiment:
        return get_embodiment(getattr(self.config, "embodiment", DEFAULT_EMBODIMENT))

    @property
    def action_layout(self) -> ActionLayout:
        """The layout of the action space the policy acts in (``--policy.keyboard_action_space``)."""
        return self.embodiment.action_layout(policy_action_space_for(self.embodiment, self.config))

    @property
    def flow_module(self):
        return getattr(self, self.flow_module_attr)

    @property
    def num_flow_steps(self) -> int:
        """Euler steps of the parent's flow loop (its config names the field)."""
        return int(self.config.num_inference_steps)

    @property
    def action_dim(self) -> int:
        return int(self.config.output_features["action"].shape[0])

    @property
    def action_normalizer(self) -> ActionNormalizer | None:
        return self.steering_state.normalizer

    def set_action_normalizer(self, normalizer: ActionNormalizer | None) -> None:
        self.steering_state.normalizer = normalizer

    @property
    def steering_source(self) -> Callable[[dict], Any] | None:
        return self.steering_state.source

    @steering_source.setter
    def steering_source(self, source: Callable[[dict], Any] | None) -> None:
        self.steering_state.source = source

    @property
    def last_steering_diagnostics(self) -> SteeringDiagnostics | None:
        """Diagnostics of the last chunk, or None if it was not steered."""
        st = self.steering_state
        if callable(st.diagnostics):
            st.diagnostics = st.diagnostics()
        return st.diagnostics

    def set_steering(
        self,
        action: Tensor | None,
        *,
        normalized: bool = False,
        dims: list[int] | None = None,
        signature: Any = None,
        level: float = 0.0,
    ) -> None:
        """Hold a steering input (raw robot units unless ``normalized``) until cleared.

        ``action`` is ``(A,)``, ``(T, A)`` or batched; ``dims`` overrides ``steering.dims`` for it.
        ``signature`` (hashable, e.g. the held keys) is what re-planning compares: a keyboard input
        whose IK action drifts with the joint state is "unchanged" while the same keys are held.
        Without it the action values themselves are compared. ``level``: the escalation level in
        [0, 1] the input was made at; its chunk is pushed for ``steering.escalation``'s K.
        """
        self.steering_state.held = (
            None
            if action is None
            else HeldInput(
                torch.as_tensor(action, dtype=torch.float32),
                normalized,
                None if dims is None else list(dims),
                signature,
                float(level),
            )
        )

    def clear_steering(self) -> None:
        self.set_steering(None)

    # -- seams for experiments ------------------------------------------------------------------
    @contextlib.contextmanager
    def observe_chunks(self, observer: ChunkObserver) -> Iterator[None]:
        """Within the block, ``observer(batch, actions, steered)`` sees every chunk the policy samples."""
        observers = self.steering_state.observers
        observers.append(observer)
        try:
            yield
        finally:
            observers.remove(observer)

    @torch.no_grad()
    def sample_unsteered(self, batch: dict[str, Tensor], **kwargs) -> Tensor:
        """The parent's own chunk for ``batch``, leaving the RNG stream and the steering state as they were."""
        rng = torch.get_rng_state()
        try:
            return super().predict_action_chunk(dict(batch), **kwargs)
        finally:
            torch.set_rng_state(rng)

    @torch.no_grad()
    def check_flow_loop(self, batch: dict[str, Tensor], noise: Tensor) -> None:
        """Raise :class:`SteeringUnavailableError` unless the parent samples as the velocity hook
        relies on (the module docstring): one ``denoise_step`` per Euler step looked up on the flow
        module with ``x_t`` / ``timestep`` by keyword, ``noise`` as the state at t = 1, t from 1 in
        steps of ``-1 / num_flow_steps``, ``x <- x + dt * v``. For a new parent class (and the
        tests, which run it on every supported one, so a LeRobot release that changes the loop fails)."""
        n = self.num_flow_steps
        seen: list[tuple[Tensor, Tensor, Tensor]] = []

        def record(denoise_step, args, kwargs):
            v = denoise_step(*args, **kwargs)
            seen.append((kwargs["x_t"].clone(), kwargs["timestep"].clone(), v.clone()))
            return v

        problems = []
        try:
            with self.velocity_hook(record):
                out = self.sample_unsteered(batch, noise=noise.clone())
        except KeyError as e:
            problems.append(f"denoise_step is not called with {e} by keyword")
        if not problems:
            if len(seen) != n:
                problems.append(f"{len(seen)} denoise_step calls for {n} Euler steps")
            elif not torch.equal(seen[0][0], noise):
                problems.append("noise= is not the state at t = 1")
            else:
                times = torch.stack([t.reshape(-1)[0] for _, t, _ in seen])
                if not torch.allclose(times, 1 - torch.arange(n, device=times.device) / n):
                    problems.append(f"the steps' times are {times.tolist()}, not 1 - k / {n}")
                for (x0, _, v0), (x1, _, _) in zip(seen[:-1], seen[1:], strict=True):
                    if not torch.allclose(x1, x0 - v0 / n, atol=1e-5):
                        problems.append("a step is not x <- x + dt * v")
                        break
                x_last, _, v_last = seen[-1]
                if not torch.allclose(out, (x_last - v_last / n)[..., : self.action_dim], atol=1e-5):
                    problems.append("the chunk is not the last Euler step's state")
        if "denoise_step" in self.flow_module.__dict__:
            problems.append("the velocity hook was not removed")
        if problems:
            raise SteeringUnavailableError(
                f"{type(self).__name__}'s flow loop is not what steering relies on: {'; '.join(problems)}"
            )

    @contextlib.contextmanager
    def velocity_hook(self, hook: VelocityHook) -> Iterator[None]:
        """Within the block, every Euler step's velocity is ``hook(denoise_step, args, kwargs)``.

        Re-entrant: a nested hook wraps the one outside it, and leaving a block (also by an
        exception) restores exactly what was there before.
        """
        module = self.flow_module
        outer = module.__dict__.get("denoise_step")  # a hook of an enclosing block, if any
        inner = module.denoise_step

        def hooked(*args, **kwargs):
            return hook(inner, args, kwargs)

        module.denoise_step = hooked
        try:
            yield
        finally:
            if outer is None:
                del module.denoise_step
            else:
                module.denoise_step = outer

    # -- resolving the input ----------------------------------------------------------------------
    def _uses_source(self) -> bool:
        return self.steering_state.source is not None or bool(getattr(self.config, "key_source", None))

    def _current_input(
        self, explicit: Tensor | None, explicit_normalized: bool, batch: dict | None = None
    ) -> HeldInput | None:
        """The steering input for this chunk, or None."""
        st = self.steering_state
        if explicit is not None:
            return HeldInput(torch.as_tensor(explicit, dtype=torch.float32), explicit_normalized)
        if st.held is not None:
            return st.held
        if self._uses_source():
            return self._poll_source(batch)
        return None

    def source_observation(self, batch: dict | None) -> dict[str, Tensor]:
        """What a steering source sees of the policy's observation: ``observation.state`` in robot
        units (the batch holds it normalised), or nothing without the policy's state statistics."""
        state = None if batch is None else batch.get(OBS_STATE)
        norm = self.steering_state.state_normalizer
        if not isinstance(state, Tensor) or norm is None:
            return {}
        return {OBS_STATE: norm.unnormalize(state.float())}

    def _poll_source(self, batch: dict | None = None) -> HeldInput | None:
        """Read the steering source once."""
        st = self.steering_state
        if st.source is None:
            st.source = build_steering_source(self.config)
        u = st.source(self.source_observation(st.tick_batch if st.tick_batch is not None else batch))
        if u is None:
            return None
        # A source may return a plain action or an object with .action / .dims / .signature (keyboard).
        dims = getattr(u, "dims", None)
        return HeldInput(
            torch.as_tensor(getattr(u, "action", u), dtype=torch.float32),
            False,
            list(dims) if dims is not None else None,
            getattr(u, "signature", None),
            float(getattr(u, "level", 0.0)),
        )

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
    def _noise_shape(self, batch_size: int) -> tuple[int, int, int]:
        return (batch_size, self.config.chunk_size, self.config.max_action_dim)

    @staticmethod
    def _batch_size_and_device(batch: dict[str, Any]) -> tuple[int, torch.device]:
        for v in batch.values():
            if isinstance(v, Tensor) and v.dim() > 0:
                return int(v.shape[0]), v.device
        raise InvalidInputError("cannot infer the batch size: the batch has no tensors")

    @torch.no_grad()
    def predict_action_chunk(self, batch: dict[str, Tensor], **kwargs) -> Tensor:
        steer_action = kwargs.pop("steer_action", None)
        steer_normalized = bool(kwargs.pop("steer_normalized", False))
        steer_dims = kwargs.pop("steer_dims", None)
        cfg = self.steering_config
        st = self.steering_state
        inp = self._current_input(steer_action, steer_normalized, batch)
        u, dims = (None, None) if inp is None else (inp.action, inp.dims)
        if steer_dims is not None:
            dims = list(steer_dims)
        st.last_input = self._signature(inp)
        if u is not None:
            u = check_user_action(u, self.action_dim, cfg)
        if u is None or cfg.tau == 0:
            st.diagnostics = None
            actions = super().predict_action_chunk(batch, **kwargs)
            self._notify(batch, actions, False)
            return actions

        bsize, device = self._batch_size_and_device(batch)
        if u.dim() == 1:
            u = u[None]
        if u.dim() == 2 and u.shape[0] != bsize:
            u = u[None]  # (T, A): one time-varying action for the whole batch
        u = u.to(device)
        u_norm = u if inp.normalized else self.normalize_steering_action(u)
        shape = self._noise_shape(bsize)
        noise = kwargs.pop("noise", None)
        if noise is None:
            noise = self.flow_module.sample_noise(shape, device)
        # A caller that names an inference delay (RTC's engine) drops the chunk's first steps: the
        # intent starts after them. With RTC guiding this chunk toward the previous one, RTC also
        # leaves the steered entries alone (policies/rtc.py).
        rtc = steered_rtc_processor(self) if kwargs.get("prev_chunk_left_over") is not None else None
        start = int(kwargs.get("inference_delay") or 0)
        mask = self._mask(shape, cfg, dims, device, start)
        u_full = expand_user_action(u_norm, shape, start)
        num_steps = kwargs.get("num_steps") or self.num_flow_steps
        sampler = _ParentSampler(self, super().predict_action_chunk, batch, kwargs, num_steps)
        k = cfg.perturb_steps
        if inp.level > 0:
            layout = self.action_layout
            # The push adds the user action at every pushed step: toward a velocity or a delta that
            # is a stronger intent, but an absolute position (the joints of a position policy, a
            # gripper opening) would be overshot K-fold. Those escalate by the key's speed alone.
            absolute = layout.space == JOINT_POSITION or layout.gripper_dim in (dims or [])
            if not absolute:
                k = cfg.escalation.perturb_steps_at(inp.level, cfg.perturb_steps)
        run_cfg = cfg if k == cfg.perturb_steps else replace(cfg, perturb_steps=k)
        st.last_perturb_steps = k
        with rtc.without_guidance_on(mask) if rtc is not None else contextlib.nullcontext():
            chunk = STRATEGIES[cfg.mode].sample(sampler, noise, u_full, mask, run_cfg)
        # Computed when first read: most control loops never look at them.
        st.diagnostics = chunk.diagnostics
        self._notify(batch, chunk.actions, True)
        return chunk.actions

    def _notify(self, batch: dict, actions: Tensor, steered: bool) -> None:
        observers = self.steering_state.observers
        if observers:  # the control loop's usual case: nobody observes, nothing to copy
            for observer in list(observers):
                observer(batch, actions, steered)

    def _mask(self, shape, cfg: SteeringConfig, dims: list[int] | None, device, start: int = 0) -> Tensor:
        """The steered-entry mask, rebuilt only when its inputs change (not every chunk)."""
        # Keyed on the requested dims: resolving and validating them runs only when they change.
        key = (tuple(shape[1:]), cfg.tau, tuple(cfg.dims if dims is None else dims), str(device), start)
        st = self.steering_state
        if st.mask is None or st.mask[0] != key:
            resolved = resolve_dims(
                cfg if dims is None else replace(cfg, dims=dims), self.action_dim, self.action_layout.arm_dims
            )
            st.mask = (key, steer_mask(shape, cfg.tau, resolved, device=device, start=start))
        return st.mask[1]

    def init_rtc_processor(self):
        """The parent's RTC processor, as one that composes with steering (:mod:`.rtc`)."""
        parent = getattr(super(), "init_rtc_processor", None)
        if parent is None:
            return
        parent()
        if self.rtc_processor is not None and not isinstance(self.rtc_processor, SteeredRTCProcessor):
            self.rtc_processor = SteeredRTCProcessor(self.config.rtc_config)
            module = self.__dict__.get("_modules", {}).get(self.flow_module_attr)
            if module is not None:  # the parent's __init__ passes it to the module it builds after
                module.rtc_processor = self.rtc_processor

    @staticmethod
    def _signature(inp: HeldInput | None):
        """What re-planning compares: the input's signature when it has one, else its values."""
        if inp is None:
            return None
        return inp.signature if inp.signature is not None else inp.action.detach().clone()

    @staticmethod
    def _same(a, b) -> bool:
        if isinstance(a, Tensor) or isinstance(b, Tensor):
            return (
                isinstance(a, Tensor) and isinstance(b, Tensor) and a.shape == b.shape and torch.equal(a, b)
            )
        return a == b

    @torch.no_grad()
    def select_action(self, batch: dict[str, Tensor], **kwargs) -> Tensor:
        """The parent's queued select_action, plus re-planning when the steering input changes.

        When the input (held, or read from the source) differs from the one the queued chunk was
        made with, the queue is dropped so the next action comes from a fresh steered chunk.
        """
        st = self.steering_state
        # The source sees this observation, not what the parent passes on to predict_action_chunk
        # (e.g. stacked with its history).
        st.tick_batch = batch
        try:
            return self._select_action(batch, **kwargs)
        finally:
            st.tick_batch = None

    def _select_action(self, batch: dict[str, Tensor], **kwargs) -> Tensor:
        st = self.steering_state
        if getattr(self.config, "replan_on_steering_change", True) and self.count_queued_actions() > 0:
            held_from_source = st.held is None and self._uses_source()
            if held_from_source:
                # The source is polled once per tick; hold this reading for predict_action_chunk.
                current = self._poll_source(batch)
                st.held = current
            else:
                current = self._current_input(None, False, batch)
            if not self._same(self._signature(current), st.last_input):
                self.drop_queued_actions()
            try:
                return super().select_action(batch, **kwargs)
            finally:
                if held_from_source:
                    self.clear_steering()
        return super().select_action(batch, **kwargs)

    def reset(self):
        """The parent's reset (a new episode), and the steering source's schedule restarts."""
        super().reset()
        restart = getattr(self.steering_state.source, "restart", None)
        if restart is not None:
            restart()

    # -- loading ----------------------------------------------------------------------------------
    def load_state_dict(self, state_dict, strict: bool = True, assign: bool = False):
        # Records what the parent's from_pretrained loaded: it swallows failures and returns a
        # randomly initialised model, which from_pretrained turns into an error.
        rec = self.steering_state.load_report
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
        rep = policy.steering_state.load_report
        if check:
            problem = None
            if rep.get("error"):
                problem = f"loading the weights failed: {rep['error']}"
            elif not rep.get("loaded"):
                problem = "no weights were loaded (model.safetensors missing or unreadable)"
            elif rep.get("missing") or rep.get("unexpected"):
                problem = (
                    f"{len(rep['missing'])} missing keys (e.g. {rep['missing'][:3]}), "
                    f"{len(rep['unexpected'])} unexpected keys (e.g. {rep['unexpected'][:3]})"
                )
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
            policy.steering_state.state_normalizer = ActionNormalizer.from_pretrained_dir(
                path, feature=OBS_STATE
            )
        return policy


def _local_dir(name_or_path, kwargs) -> str | None:
    p = Path(str(name_or_path))
    if p.is_dir():
        return str(p)
    try:  # a hub id already in the local cache
        from huggingface_hub import snapshot_download

        return snapshot_download(str(name_or_path), local_files_only=True, revision=kwargs.get("revision"))
    except Exception:  # noqa: BLE001 - no cached copy: steering then needs an explicit normaliser
        return None
