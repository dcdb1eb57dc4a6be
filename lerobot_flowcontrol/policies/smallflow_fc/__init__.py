from .configuration_smallflow_fc import SmallFlowFCConfig
from .processor_smallflow_fc import (  # registers the steps for from_pretrained
    ObjectOffsetsProcessorStep,
    TCPPositionProcessorStep,
)

__all__ = ["ObjectOffsetsProcessorStep", "SmallFlowFCConfig", "TCPPositionProcessorStep"]
