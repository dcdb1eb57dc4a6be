"""What a CLI prints when torchcodec cannot load FFmpeg (issue 44), shared by the recording tests.

LeRobot 0.7.1 prints the two warnings; older LeRobot / torchcodec print the 60-line traceback that
starts with the first message.
"""

from __future__ import annotations

TORCHCODEC_FAILURES = (
    "Could not load libtorchcodec",
    "TorchCodec could not load the FFmpeg libraries",
    "Falling back to 'pyav'",
)
SETUP_HINT = "run scripts/setup_system.sh as root (or `make test`), which installs the FFmpeg libraries"


def torchcodec_failures(output: str) -> list[str]:
    """The failure messages in ``output`` (none when torchcodec decodes)."""
    return [m for m in TORCHCODEC_FAILURES if m in output]
