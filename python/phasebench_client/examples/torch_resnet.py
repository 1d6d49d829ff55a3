"""A torchvision-style ResNet-18 with random weights as a phasebench embedder (opt-in:
`pip install "./python[torch]" torchvision`). Replace the weights with your own model's.

    phasebench eval offline --data DIR --split test \
        --embedder "external:python3 -m phasebench_client.examples.torch_resnet" --out OUT
"""

import numpy as np
import torch
import torchvision

from phasebench_client import serve

torch.manual_seed(0)
torch.set_num_threads(1)
MODEL = torchvision.models.resnet18(weights=None, num_classes=32).eval()
MEAN = torch.tensor([0.485, 0.456, 0.406]).view(1, 3, 1, 1)
STD = torch.tensor([0.229, 0.224, 0.225]).view(1, 3, 1, 1)


@torch.no_grad()
def embed(images: np.ndarray) -> np.ndarray:
    """[N, H, W, 3] uint8 -> [N, 32] float32, unit length."""
    x = torch.from_numpy(images).permute(0, 3, 1, 2).float() / 255.0
    e = MODEL((x - MEAN) / STD)
    return torch.nn.functional.normalize(e, dim=1).numpy()


def main() -> None:
    serve(embed)


if __name__ == "__main__":
    main()
