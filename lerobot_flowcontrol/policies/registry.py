"""What a saved pipeline of the plugin's may name, registered with LeRobot's processor registry."""

from __future__ import annotations


def register_processor_steps() -> None:
    """Register the package's processor steps, so saved pipelines that name them load."""
    from .pi05_fc import processor_pi05_fc  # noqa: F401  (defines flowcontrol_pi05_prompt_state)
    from .smallflow_fc import processor_smallflow_fc  # noqa: F401  (flowcontrol_tcp_position)
    from .tokenizers import packaged_tokenizer_step

    packaged_tokenizer_step()
