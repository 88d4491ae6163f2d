"""EgoFormer's fusions on the synthetic dataset (the figures of docs/egoformer.md "Measured"):
``tiny_config(epochs=8)``, 128 train and 64 held-out ``SyntheticEgoFormerDataset`` samples (seeds 0
and 1), seed 0, one thread — the setting of ``tests/models/test_egoformer_train.py``.

    .venv/bin/python benchmarks/egoformer_synthetic.py [--fusions sum concat] [--epochs 8]
"""

from __future__ import annotations

import single_thread  # noqa: F401  (first: one BLAS thread, set before numpy loads)

import argparse
import time

import torch

from eh_models.config import tiny_config
from eh_models.dataset import SyntheticEgoFormerDataset
from eh_models.train import train_egoformer


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--fusions", nargs="+", default=["sum", "concat"])
    parser.add_argument("--epochs", type=int, default=8)
    args = parser.parse_args()
    torch.set_num_threads(1)
    print("| fusion | params | total loss first -> last | held-out BEV acc first -> last "
          "| held-out x-z median m first -> last | s/epoch |")
    print("| --- | ---: | --- | --- | --- | ---: |")
    for fusion in args.fusions:
        config = tiny_config(epochs=args.epochs, fusion=fusion)
        train, val = SyntheticEgoFormerDataset(config, 128, seed=0), SyntheticEgoFormerDataset(config, 64, seed=1)
        start = time.perf_counter()
        result = train_egoformer(config, train, val_dataset=val)
        h = result.history
        params = sum(p.numel() for p in result.model.parameters())
        print(f"| {fusion} | {params:,} | {h[0]['loss_total']:.3f} -> {h[-1]['loss_total']:.3f} "
              f"| {h[0]['val_bev_acc']:.2f} -> {h[-1]['val_bev_acc']:.2f} "
              f"| {h[0]['val_root_xz_median_m']:.2f} -> {h[-1]['val_root_xz_median_m']:.2f} "
              f"| {(time.perf_counter() - start) / len(h):.1f} |", flush=True)


if __name__ == "__main__":
    main()
