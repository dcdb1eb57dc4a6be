from .configuration_smolvla_fc import SmolVLAFCConfig

__all__ = ["SmolVLAFCConfig"]
