from .configuration_pi0_fc import PI0FCConfig

__all__ = ["PI0FCConfig"]
