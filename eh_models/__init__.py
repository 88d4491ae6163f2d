"""eh_models: PyTorch models. EgoFormer (encoders, decoders, losses, BEV binning, training loop,
checkpoints, dataset format). Imports eh_core only; never dagster."""

from eh_models.bev import BevGrid, decode_heatmaps, y_on_ground_plane
from eh_models.checkpoint import LoadReport, load_checkpoint, load_mae_state_dict, save_checkpoint
from eh_models.config import EgoFormerConfig, paper_config, tiny_config
from eh_models.dataset import EgoFormerDataset, SyntheticEgoFormerDataset, validate_sample
from eh_models.egoformer import EgoFormer, EgoFormerOutput
from eh_models.losses import EgoFormerLoss
from eh_models.train import TrainResult, evaluate, train_egoformer

__all__ = [
    "BevGrid", "EgoFormer", "EgoFormerConfig", "EgoFormerDataset", "EgoFormerLoss", "EgoFormerOutput",
    "LoadReport", "SyntheticEgoFormerDataset", "TrainResult", "decode_heatmaps", "evaluate", "load_checkpoint",
    "load_mae_state_dict", "paper_config", "save_checkpoint", "tiny_config", "train_egoformer", "validate_sample",
    "y_on_ground_plane",
]
