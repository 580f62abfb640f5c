"""The SimDiff network: the MDM backbone, the Sim Encoder and Motion Adapters, CFG, and checkpoints.

- :mod:`.config`: :class:`BackboneConfig`, :class:`AdapterConfig` (frozen dataclasses, JSON round trip).
- :mod:`.backbone`: :class:`MDMBackbone`, state-dict compatible with the official MDM HumanML3D model.
- :mod:`.adapters`: :class:`SimEncoder`, :class:`MotionAdapter`, :class:`MotionAdapters`.
- :mod:`.simdiff_model`: :class:`SimDiffModel` (backbone + adapters, alpha per call), :class:`CFGDenoiser`.
- :mod:`.checkpoint`: :func:`load_mdm_checkpoint` (official files), :func:`save_checkpoint` /
  :func:`load_checkpoint` (SimDiff's own full and adapter-only files).
"""
from simdiff.model.adapters import MotionAdapter, MotionAdapters, SimEncoder
from simdiff.model.backbone import MDMBackbone
from simdiff.model.checkpoint import (Checkpoint, ModelConfig, load_checkpoint, load_mdm_checkpoint, read_mdm_args,
                                      save_checkpoint)
from simdiff.model.config import AdapterConfig, BackboneConfig
from simdiff.model.simdiff_model import CFGDenoiser, SimDiffModel

__all__ = [
    "AdapterConfig", "BackboneConfig", "MDMBackbone", "SimEncoder", "MotionAdapter", "MotionAdapters",
    "SimDiffModel", "CFGDenoiser", "Checkpoint", "ModelConfig", "load_checkpoint", "load_mdm_checkpoint",
    "read_mdm_args", "save_checkpoint",
]
