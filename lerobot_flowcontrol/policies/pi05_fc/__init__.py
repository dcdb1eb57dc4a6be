from .configuration_pi05_fc import PI05FCConfig

__all__ = ["PI05FCConfig"]
