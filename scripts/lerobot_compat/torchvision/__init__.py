"""Stand-in for torchvision inside `.venv-lerobot` (see docs/lerobot.md, "The check's environment").

The only torchvision wheel for torch 2.13 here is a CUDA build whose compiled operators do not
load beside the CPU torch. lerobot 0.4.4 reads image features through
`torchvision.transforms.ToTensor` alone; its video path (`torchvision.io`) is not used by the check
and fails loudly here.
"""

from torchvision import transforms

__version__ = "0.0.0+jepa-shield-stub"
__all__ = ["transforms"]


def set_video_backend(backend: str) -> None:
    raise NotImplementedError("torchvision stub: no video backends (docs/lerobot.md)")
