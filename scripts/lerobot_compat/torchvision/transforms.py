"""`ToTensor` with torchvision's semantics: PIL image [H, W, C] uint8 -> float32 [C, H, W] / 255."""

import numpy as np
import torch


class ToTensor:
    def __call__(self, pic: object) -> torch.Tensor:
        arr = np.asarray(pic)
        if arr.ndim == 2:
            arr = arr[:, :, None]
        if arr.dtype != np.uint8:
            raise TypeError(f"torchvision stub ToTensor: uint8 images only, got {arr.dtype}")
        return torch.from_numpy(np.ascontiguousarray(arr.transpose(2, 0, 1))).float().div(255.0)
