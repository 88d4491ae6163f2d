"""EgoFormer inference speed on CPU: instances per second for the tiny and the paper-size config.

    .venv/bin/python benchmarks/egoformer_speed.py [--threads 2] [--batch 8] [--big-iters 2]

One instance = one detected person: its RGB/left/right images, box mask and crop (all H x W).
Random inputs (speed does not depend on values). Prints a markdown table.
"""

from __future__ import annotations

import argparse
import time

import torch

from eh_models.config import paper_config, tiny_config
from eh_models.egoformer import EgoFormer


def instances_per_second(config, batch: int, iters: int, warmup: int = 1) -> tuple[float, int]:
    torch.manual_seed(0)
    model = EgoFormer(config).eval()
    h, w = config.image_height, config.image_width
    x = [torch.randn(batch, 3, h, w) for _ in range(3)] + [torch.rand(batch, 1, h, w), torch.randn(batch, 3, h, w)]
    with torch.inference_mode():
        for _ in range(warmup):
            model(*x)
        t0 = time.perf_counter()
        for _ in range(iters):
            model(*x)
        dt = time.perf_counter() - t0
    return batch * iters / dt, sum(p.numel() for p in model.parameters())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--batch", type=int, default=8)
    parser.add_argument("--tiny-iters", type=int, default=20)
    parser.add_argument("--big-iters", type=int, default=2)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    print(f"| config | input | params | batch | iters | instances/s (CPU, {args.threads} threads) |")
    print("| --- | --- | ---: | ---: | ---: | ---: |")
    for name, config, iters in (("tiny", tiny_config(), args.tiny_iters), ("paper (ViT-Base x3)", paper_config(), args.big_iters)):
        ips, params = instances_per_second(config, args.batch, iters)
        print(f"| {name} | {config.image_height}x{config.image_width} | {params / 1e6:.1f} M | {args.batch} | {iters} | {ips:.2f} |", flush=True)


if __name__ == "__main__":
    main()
