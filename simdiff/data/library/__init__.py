"""The built-in motion library: procedurally generated, text-annotated human motion (code only, no data).

``build_library(out, clips, seed)`` writes it in the HumanML3D folder format (``simdiff-dataset library``);
``generate_clip(index, seed)`` makes one clip. Families live in ``locomotion``, ``jumping`` and ``gestures``;
``body`` is the rig (template bone lengths, leg IK), ``gait`` and ``jumps`` plan feet and flights,
``captions`` writes tagged sentences, ``artifacts`` adds capture-like flaws to a documented share of clips.
See docs/library.md.
"""
from __future__ import annotations

from simdiff.data.library import gestures, jumping, locomotion  # noqa: F401  (registers the families)
from simdiff.data.library.build import ARTIFACT_SHARE, LibraryClip, build_library, family_names, generate_clip
from simdiff.data.library.family import FAMILIES

__all__ = ["ARTIFACT_SHARE", "FAMILIES", "LibraryClip", "build_library", "family_names", "generate_clip"]
