"""World-model training: the objective of Eq. (total), the trainer (AdamW, cosine, resume,
DDP) and in-domain JEPA pretraining of the jepa-vit encoder."""

from jepa_shield.train.losses import LossConfig, total_loss
from jepa_shield.train.pretrain import PretrainConfig, pretrain_encoder
from jepa_shield.train.trainer import RunConfig, TrainConfig, load_run_config, train

__all__ = [
    "LossConfig",
    "PretrainConfig",
    "RunConfig",
    "TrainConfig",
    "load_run_config",
    "pretrain_encoder",
    "total_loss",
    "train",
]
