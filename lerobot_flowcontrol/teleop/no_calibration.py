"""Calibration hooks for the plugin's devices (simulated robot, keyboard teleop): nothing to calibrate."""

from __future__ import annotations


class NeedsNoCalibration:
    """Calibration hooks for devices of this plugin, which have nothing to calibrate."""

    @property
    def is_calibrated(self) -> bool:
        return True

    def calibrate(self) -> None:
        pass

    def configure(self) -> None:
        pass
