from .configuration_smallflow_fc import SmallFlowFCConfig

__all__ = ["SmallFlowFCConfig"]
