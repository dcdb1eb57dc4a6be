"""Policy types with flow-control steering. Importing this registers ``pi05_fc``, ``pi0_fc``,
``smolvla_fc`` and ``smallflow_fc``."""

from .pi0_fc.configuration_pi0_fc import PI0FCConfig
from .pi05_fc.configuration_pi05_fc import PI05FCConfig
from .smallflow_fc.configuration_smallflow_fc import SmallFlowFCConfig
from .smolvla_fc.configuration_smolvla_fc import SmolVLAFCConfig

__all__ = ["PI0FCConfig", "PI05FCConfig", "SmallFlowFCConfig", "SmolVLAFCConfig"]
