"""Policy types with flow-control steering. Importing this registers ``pi05_fc`` and ``pi0_fc``."""

from .pi0_fc.configuration_pi0_fc import PI0FCConfig
from .pi05_fc.configuration_pi05_fc import PI05FCConfig

__all__ = ["PI0FCConfig", "PI05FCConfig"]
