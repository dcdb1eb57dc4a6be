from .configuration_smallflow_fc import SmallFlowFCConfig
from .processor_smallflow_fc import TCPPositionProcessorStep  # registers the step for from_pretrained

__all__ = ["SmallFlowFCConfig", "TCPPositionProcessorStep"]
